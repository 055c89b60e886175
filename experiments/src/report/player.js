// The scenario player of `gapsim report`: draws the replay in REPLAY (a gapsim-replay/1
// object, written inline by the page) on a canvas, frame by frame at 10 Hz, with the
// metric series plotted beneath and a cursor at the current frame.
(function () {
  const R = REPLAY;
  const view = document.getElementById("view");
  const ctx = view.getContext("2d");
  const slider = document.getElementById("frame");
  const button = document.getElementById("play");
  const clock = document.getElementById("time");
  const zoom = document.getElementById("zoom");
  const frames = R.ego.x.length;
  slider.max = String(frames - 1);
  let frame = 0;
  let timer = null;

  const COLORS = {
    drivable: "#dcdcdc",
    crosswalk: "#ffffff",
    edge: "#a0a0a0",
    baseline: "#b8b8b8",
    route: "#7a9cc6",
    expert: "rgba(214, 39, 40, 0.55)",
    plan: "rgba(31, 119, 180, 0.9)",
    ego: "rgba(214, 39, 40, 0.9)",
    trail: "rgba(214, 39, 40, 0.35)",
    vehicle: "rgba(31, 119, 180, 0.75)",
    pedestrian: "rgba(148, 103, 189, 0.9)",
    bicycle: "rgba(44, 160, 44, 0.8)",
    static_object: "rgba(127, 127, 127, 0.8)",
    green: "rgba(44, 160, 44, 0.8)",
    yellow: "rgba(255, 187, 0, 0.9)",
    red: "rgba(214, 39, 40, 0.7)",
  };

  function scale() {
    return Number(zoom.value);
  }

  function screen(p, c) {
    const s = scale();
    return [view.width / 2 + (p[0] - c[0]) * s, view.height / 2 - (p[1] - c[1]) * s];
  }

  function path(points, c, close) {
    ctx.beginPath();
    points.forEach((p, i) => {
      const [x, y] = screen(p, c);
      if (i === 0) ctx.moveTo(x, y);
      else ctx.lineTo(x, y);
    });
    if (close) ctx.closePath();
  }

  function line(points, c, color, width, dash) {
    if (points.length < 2) return;
    path(points, c, false);
    ctx.strokeStyle = color;
    ctx.lineWidth = width;
    ctx.setLineDash(dash || []);
    ctx.stroke();
    ctx.setLineDash([]);
  }

  function box(x, y, heading, length, width, c, fill, dashed) {
    const [cs, sn] = [Math.cos(heading), Math.sin(heading)];
    const corners = [
      [length / 2, width / 2],
      [length / 2, -width / 2],
      [-length / 2, -width / 2],
      [-length / 2, width / 2],
    ].map(([u, v]) => [x + u * cs - v * sn, y + u * sn + v * cs]);
    path(corners, c, true);
    if (fill) {
      ctx.fillStyle = fill;
      ctx.fill();
    }
    ctx.strokeStyle = "#222";
    ctx.lineWidth = 1;
    ctx.setLineDash(dashed ? [4, 3] : []);
    ctx.stroke();
    ctx.setLineDash([]);
    // heading tick
    line([[x, y], [x + (length / 2) * cs, y + (length / 2) * sn]], c, "#222", 1);
  }

  function track(t, k) {
    return [t.x[k], t.y[k]];
  }

  function draw() {
    const c = track(R.ego, frame);
    ctx.fillStyle = "#fafafa";
    ctx.fillRect(0, 0, view.width, view.height);
    for (const poly of R.map.drivable) {
      path(poly, c, true);
      ctx.fillStyle = COLORS.drivable;
      ctx.fill();
    }
    for (const poly of R.map.crosswalks) {
      path(poly, c, true);
      ctx.fillStyle = COLORS.crosswalk;
      ctx.fill();
      ctx.strokeStyle = COLORS.edge;
      ctx.lineWidth = 1;
      ctx.stroke();
    }
    for (const lane of R.map.lanes) {
      if (lane.kind === "lane") {
        line(lane.left, c, COLORS.edge, 1);
        line(lane.right, c, COLORS.edge, 1);
      }
      line(lane.baseline, c, lane.on_route ? COLORS.route : COLORS.baseline, 1, [6, 6]);
    }
    for (const light of R.lights) {
      const state = light.states[Math.min(frame, light.states.length - 1)];
      if (!(state in COLORS)) continue;
      for (const id of light.lanes) {
        const lane = R.map.lanes[id];
        if (lane) line(lane.baseline, c, COLORS[state], 3);
      }
    }
    // the logged expert's whole path, and where it is now
    const expert = R.expert.x.map((x, k) => [x, R.expert.y[k]]);
    line(expert, c, COLORS.expert, 2);
    box(R.expert.x[frame], R.expert.y[frame], R.expert.heading[frame], R.ego_size[0], R.ego_size[1], c, null, true);
    // the ego's path so far and this iteration's plan
    line(R.ego.x.slice(0, frame + 1).map((x, k) => [x, R.ego.y[k]]), c, COLORS.trail, 3);
    if (frame < R.plans.length) line(R.plans[frame], c, COLORS.plan, 2, [5, 3]);
    for (const a of R.agents) {
      if (!a.valid[frame]) continue;
      const color = COLORS[a.kind] || COLORS.vehicle;
      if (a.kind === "pedestrian") {
        const [x, y] = screen(track(a.track, frame), c);
        ctx.beginPath();
        ctx.arc(x, y, Math.max(3, 0.5 * scale()), 0, 2 * Math.PI);
        ctx.fillStyle = color;
        ctx.fill();
        continue;
      }
      box(a.track.x[frame], a.track.y[frame], a.track.heading[frame], a.size[0], a.size[1], c, color, false);
    }
    box(c[0], c[1], R.ego.heading[frame], R.ego_size[0], R.ego_size[1], c, COLORS.ego, false);
    const t = (frame * R.dt_s).toFixed(1);
    const end = ((frames - 1) * R.dt_s).toFixed(1);
    clock.textContent = `t = ${t} s of ${end} s, ${R.ego_speed[frame].toFixed(1)} m/s`;
    slider.value = String(frame);
    document.body.dataset.frame = String(frame);
    cursors();
  }

  // the series plots: a line per series drawn once, a cursor at the frame on top
  const plots = [];
  function plot(title, values) {
    const defined = values.filter((v) => v !== null && Number.isFinite(v));
    const figure = document.createElement("figure");
    const canvas = document.createElement("canvas");
    canvas.width = 330;
    canvas.height = 70;
    const caption = document.createElement("figcaption");
    caption.textContent = title;
    figure.append(canvas, caption);
    document.getElementById("series").append(figure);
    const base = document.createElement("canvas");
    base.width = canvas.width;
    base.height = canvas.height;
    const g = base.getContext("2d");
    g.fillStyle = "#fff";
    g.fillRect(0, 0, base.width, base.height);
    g.strokeStyle = "#ddd";
    g.strokeRect(0.5, 0.5, base.width - 1, base.height - 1);
    const lo = Math.min(0, ...defined);
    let hi = Math.max(lo, ...defined);
    if (!(hi > lo)) hi = lo + 1;
    const x = (k) => 4 + (k / Math.max(1, frames - 1)) * (base.width - 8);
    const y = (v) => base.height - 6 - ((v - lo) / (hi - lo || 1)) * (base.height - 12);
    g.strokeStyle = "#1f77b4";
    g.lineWidth = 1.5;
    g.beginPath();
    let pen = false;
    values.forEach((v, k) => {
      if (v === null || !Number.isFinite(v)) {
        pen = false;
        return;
      }
      if (pen) g.lineTo(x(k), y(v));
      else g.moveTo(x(k), y(v));
      pen = true;
    });
    g.stroke();
    g.fillStyle = "#666";
    g.font = "10px sans-serif";
    g.fillText(String(+hi.toPrecision(3)), 6, 11);
    g.fillText(String(+lo.toPrecision(3)), 6, base.height - 3);
    plots.push({ canvas, base, x });
  }
  function cursors() {
    for (const p of plots) {
      const g = p.canvas.getContext("2d");
      g.drawImage(p.base, 0, 0);
      g.strokeStyle = "#d62728";
      g.beginPath();
      g.moveTo(p.x(frame), 0);
      g.lineTo(p.x(frame), p.canvas.height);
      g.stroke();
    }
  }
  plot("ego speed [m/s]", R.ego_speed);
  plot("tracking error: ego against the plan's pose for that time [m]", R.tracking_error);
  // what each metric's series holds (env/src/metrics/cls.rs)
  const SERIES = {
    no_ego_at_fault_collisions: "1 at an at-fault collision",
    drivable_area_compliance: "largest corner distance outside the drivable area, capped at 1 m",
    driving_direction_compliance: "progress along the lane over the last 1 s [m]",
    ego_is_making_progress: "progress along the expert route [m]",
    ego_progress_along_expert_route: "progress along the expert route [m]",
    time_to_collision_within_bound: "time to collision [s] (gaps: none)",
    speed_limit_compliance: "speed above the limit [m/s]",
    ego_is_comfortable: "1 where every comfort bound holds",
  };
  for (const m of R.metrics) {
    const what = SERIES[m.name] ? `: ${SERIES[m.name]}` : "";
    plot(`${m.name} ${m.score.toFixed(3)}${what}`, m.series);
  }

  function pause() {
    if (timer !== null) clearInterval(timer);
    timer = null;
    button.textContent = "play";
  }
  function play() {
    if (frame >= frames - 1) frame = 0;
    button.textContent = "pause";
    timer = setInterval(() => {
      if (frame >= frames - 1) {
        pause();
        return;
      }
      frame += 1;
      draw();
    }, R.dt_s * 1000);
  }
  button.addEventListener("click", () => (timer === null ? play() : pause()));
  slider.addEventListener("input", () => {
    frame = Number(slider.value);
    draw();
  });
  zoom.addEventListener("input", draw);
  document.addEventListener("keydown", (e) => {
    if (e.key === " ") {
      e.preventDefault();
      timer === null ? play() : pause();
    } else if (e.key === "ArrowRight") {
      frame = Math.min(frames - 1, frame + 1);
      draw();
    } else if (e.key === "ArrowLeft") {
      frame = Math.max(0, frame - 1);
      draw();
    }
  });
  draw();
})();
