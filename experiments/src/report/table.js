// Sorts a table by the column whose header is clicked (numbers as numbers, empty last).
document.querySelectorAll("table.sortable").forEach((table) => {
  const headers = table.querySelectorAll("th");
  headers.forEach((th, col) => {
    th.addEventListener("click", () => {
      const body = table.tBodies[0];
      const rows = Array.from(body.rows);
      const asc = !th.classList.contains("sorted-asc");
      headers.forEach((h) => h.classList.remove("sorted-asc", "sorted-desc"));
      th.classList.add(asc ? "sorted-asc" : "sorted-desc");
      const key = (row) => {
        const text = row.cells[col].textContent.trim();
        const x = parseFloat(text);
        return Number.isNaN(x) ? text : x;
      };
      rows.sort((a, b) => {
        const [x, y] = [key(a), key(b)];
        if (x === "" || y === "") return (x === "") - (y === "");
        const c = typeof x === "number" && typeof y === "number" ? x - y : String(x).localeCompare(String(y));
        return asc ? c : -c;
      });
      rows.forEach((r) => body.appendChild(r));
    });
  });
});
