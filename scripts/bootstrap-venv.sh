#!/usr/bin/env bash
# Creates the project's virtual environment in .venv/ (idempotent): Python 3.11 with the
# pinned packages of requirements.txt. Re-runs pip only when requirements.txt changed.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
venv="$root/.venv"
stamp="$venv/.requirements.sha256"
want="$(cat "$root/requirements.txt" "$root/requirements-nodeps.txt" | sha256sum | cut -d' ' -f1)"
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ] && [ -x "$venv/bin/python" ]; then
  exit 0
fi
py="${PYTHON:-}"
if [ -z "$py" ]; then
  for cand in python3.11 python3; do
    if command -v "$cand" >/dev/null 2>&1; then py="$cand"; break; fi
  done
fi
[ -n "$py" ] || { echo "bootstrap-venv: no python3.11 or python3 on PATH" >&2; exit 1; }
if [ ! -x "$venv/bin/python" ]; then
  echo "bootstrap-venv: creating $venv with $("$py" --version)"
  "$py" -m venv "$venv"
fi
# torch and its CUDA libraries take about 6 GB installed, and pip downloads and unpacks
# the wheels in TMPDIR first (no cache kept): refuse early, with the numbers, rather than
# fail halfway through pip.
need_gb=10
for dir in "$venv" "${TMPDIR:-/tmp}"; do
  free_gb=$(df -Pk "$dir" | awk 'NR == 2 { printf "%d", $4 / 1048576 }')
  if [ "$free_gb" -lt "$need_gb" ]; then
    echo "bootstrap-venv: $dir has ${free_gb} GB free; installing requirements.txt needs about ${need_gb} GB (torch with its CUDA libraries)" >&2
    exit 1
  fi
done
echo "bootstrap-venv: installing requirements.txt (torch is large; first run takes a few minutes)"
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check --no-cache-dir --upgrade pip
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check --no-cache-dir -r "$root/requirements.txt"
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check --no-cache-dir --no-deps -r "$root/requirements-nodeps.txt"
echo "$want" > "$stamp"
