//! Top-down pictures of a scenario, in the style of driving-paper figures: the drivable
//! area, lanes with boundaries and centre lines, crosswalks, stop lines, connectors coloured
//! by traffic-light state, agents as boxes by type, and the ego with its logged future.
//! PNG for one frame, GIF for an animation.

use crate::geometry::{OrientedBox, Point, Pose};
use crate::map::{AreaKind, LaneKind, LineKind};
use crate::scenario::{AgentKind, LightState, Scenario};
use crate::sim::SimulationHistory;
use std::path::Path;
use thiserror::Error;
use tiny_skia::{
    Color, FillRule, LineCap, LineJoin, Paint, PathBuilder, Pixmap, Stroke, StrokeDash, Transform,
};

/// Why a picture could not be made or written.
#[derive(Debug, Error)]
pub enum RenderError {
    /// A bad option.
    #[error("render: {0}")]
    Options(String),
    /// Writing failed.
    #[error("{path}: {message}")]
    Write {
        /// The file.
        path: String,
        /// What failed.
        message: String,
    },
}

/// Smallest image side [px] that [`RenderOptions::validate`] accepts.
pub const MIN_IMAGE_SIZE: u32 = 16;

/// Largest image side [px] that [`RenderOptions::validate`] accepts: an 8192 x 8192 frame
/// takes 256 MiB as RGBA (and fits a GIF's 16-bit sizes).
pub const MAX_IMAGE_SIZE: u32 = 8192;

/// What to draw and how large.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderOptions {
    /// Image width [px].
    pub width: u32,
    /// Image height [px].
    pub height: u32,
    /// Scale [px per m].
    pub pixels_per_meter: f64,
    /// View centre; `None` follows the ego's box centre.
    pub center: Option<Point>,
    /// Seconds of the ego's logged future drawn ahead of it.
    pub future_s: f64,
}

impl RenderOptions {
    /// Checks the options before anything is allocated: `width` and `height` in
    /// [`MIN_IMAGE_SIZE`]`..=`[`MAX_IMAGE_SIZE`], a positive finite `pixels_per_meter`, a
    /// finite `center` and a finite non-negative `future_s`.
    pub fn validate(&self) -> Result<(), RenderError> {
        for (name, v) in [("width", self.width), ("height", self.height)] {
            if !(MIN_IMAGE_SIZE..=MAX_IMAGE_SIZE).contains(&v) {
                return Err(RenderError::Options(format!(
                    "{name} {v} px: expected {MIN_IMAGE_SIZE} to {MAX_IMAGE_SIZE} px"
                )));
            }
        }
        if !(self.pixels_per_meter.is_finite() && self.pixels_per_meter > 0.0) {
            return Err(RenderError::Options(format!(
                "pixels_per_meter {}: expected a positive finite scale",
                self.pixels_per_meter
            )));
        }
        if let Some(c) = self
            .center
            .filter(|c| !(c[0].is_finite() && c[1].is_finite()))
        {
            return Err(RenderError::Options(format!(
                "center {c:?}: expected finite coordinates"
            )));
        }
        if !(self.future_s.is_finite() && self.future_s >= 0.0) {
            return Err(RenderError::Options(format!(
                "future_s {}: expected a finite non-negative duration",
                self.future_s
            )));
        }
        Ok(())
    }
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self {
            width: 800,
            height: 800,
            pixels_per_meter: 8.0,
            center: None,
            future_s: 8.0,
        }
    }
}

fn rgb(r: u8, g: u8, b: u8) -> Color {
    Color::from_rgba8(r, g, b, 255)
}

fn rgba(r: u8, g: u8, b: u8, a: u8) -> Color {
    Color::from_rgba8(r, g, b, a)
}

/// Palette (matplotlib-like colours, as in most driving papers).
struct Palette;
impl Palette {
    const BACKGROUND: (u8, u8, u8) = (255, 255, 255);
    const DRIVABLE: (u8, u8, u8) = (220, 220, 220);
    const PICKUP: (u8, u8, u8) = (205, 222, 240);
    const LANE_EDGE: (u8, u8, u8) = (150, 150, 150);
    const BASELINE: (u8, u8, u8) = (180, 180, 180);
    const CROSSWALK: (u8, u8, u8) = (120, 120, 120);
    const ROAD_EDGE: (u8, u8, u8) = (60, 60, 60);
    const EGO: (u8, u8, u8) = (214, 39, 40);
    const VEHICLE: (u8, u8, u8) = (31, 119, 180);
    const PEDESTRIAN: (u8, u8, u8) = (148, 103, 189);
    const BICYCLE: (u8, u8, u8) = (44, 160, 44);
    const STATIC: (u8, u8, u8) = (140, 86, 75);
}

fn c3(c: (u8, u8, u8)) -> Color {
    rgb(c.0, c.1, c.2)
}

/// A drawing surface in world coordinates.
struct Canvas {
    pixmap: Pixmap,
    transform: Transform,
    scale: f32,
}

impl Canvas {
    fn new(o: &RenderOptions, center: Point) -> Result<Self, RenderError> {
        let pixmap = Pixmap::new(o.width, o.height).ok_or_else(|| {
            RenderError::Options(format!("bad image size {}x{}", o.width, o.height))
        })?;
        let s = o.pixels_per_meter as f32;
        // world -> pixels: x right, y up (flip), centred.
        let transform = Transform::from_row(
            s,
            0.0,
            0.0,
            -s,
            o.width as f32 / 2.0 - s * center[0] as f32,
            o.height as f32 / 2.0 + s * center[1] as f32,
        );
        let mut c = Self {
            pixmap,
            transform,
            scale: s,
        };
        c.pixmap.fill(c3(Palette::BACKGROUND));
        Ok(c)
    }

    fn path(points: &[Point], close: bool) -> Option<tiny_skia::Path> {
        let mut pb = PathBuilder::new();
        let mut it = points.iter();
        let first = it.next()?;
        pb.move_to(first[0] as f32, first[1] as f32);
        for p in it {
            pb.line_to(p[0] as f32, p[1] as f32);
        }
        if close {
            pb.close();
        }
        pb.finish()
    }

    fn fill(&mut self, points: &[Point], color: Color) {
        if let Some(path) = Self::path(points, true) {
            let mut paint = Paint::default();
            paint.set_color(color);
            paint.anti_alias = true;
            self.pixmap
                .fill_path(&path, &paint, FillRule::EvenOdd, self.transform, None);
        }
    }

    /// Strokes a polyline; `width_px` in pixels whatever the scale, `dash` in pixels.
    fn stroke(
        &mut self,
        points: &[Point],
        color: Color,
        width_px: f32,
        dash: Option<(f32, f32)>,
        close: bool,
    ) {
        if let Some(path) = Self::path(points, close) {
            let mut paint = Paint::default();
            paint.set_color(color);
            paint.anti_alias = true;
            let mut stroke = Stroke {
                width: width_px / self.scale,
                line_cap: LineCap::Round,
                line_join: LineJoin::Round,
                ..Stroke::default()
            };
            if let Some((on, off)) = dash {
                stroke.dash = StrokeDash::new(vec![on / self.scale, off / self.scale], 0.0);
            }
            self.pixmap
                .stroke_path(&path, &paint, &stroke, self.transform, None);
        }
    }

    fn draw_box(&mut self, b: &OrientedBox, fill: Color, outline: Color) {
        let corners = b.corners();
        self.fill(&corners, fill);
        self.stroke(&corners, outline, 1.2, None, true);
        // heading tick: from the centre to the middle of the front edge
        let front = [
            (corners[0][0] + corners[3][0]) / 2.0,
            (corners[0][1] + corners[3][1]) / 2.0,
        ];
        self.stroke(
            &[[b.center.x, b.center.y], front],
            outline,
            1.2,
            None,
            false,
        );
    }
}

/// An RGBA image.
pub struct Image {
    pixmap: Pixmap,
}

impl Image {
    /// Width [px].
    pub fn width(&self) -> u32 {
        self.pixmap.width()
    }

    /// Height [px].
    pub fn height(&self) -> u32 {
        self.pixmap.height()
    }

    /// Row-major RGB bytes (height x width x 3), as gymnasium's `rgb_array` expects.
    pub fn to_rgb(&self) -> Vec<u8> {
        self.pixmap
            .pixels()
            .iter()
            .flat_map(|p| {
                let c = p.demultiply();
                [c.red(), c.green(), c.blue()]
            })
            .collect()
    }

    /// Writes a PNG.
    pub fn save_png(&self, path: &Path) -> Result<(), RenderError> {
        let bytes = self.pixmap.encode_png().map_err(|e| RenderError::Write {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        crate::scenario::write_atomic_bytes(path, &bytes).map_err(|e| RenderError::Write {
            path: path.display().to_string(),
            message: e.to_string(),
        })
    }
}

fn light_color(s: LightState) -> Option<Color> {
    match s {
        LightState::Green => Some(rgba(44, 160, 44, 150)),
        LightState::Yellow => Some(rgba(255, 187, 0, 170)),
        LightState::Red => Some(rgba(214, 39, 40, 110)),
        LightState::Unknown => None,
    }
}

/// Draws frame `frame` of the scenario's logs.
pub fn render_frame(s: &Scenario, frame: usize, o: &RenderOptions) -> Result<Image, RenderError> {
    draw(s, frame, None, o)
}

/// Draws iteration `k` of a simulated run: the simulated ego (red), the logged expert
/// (grey outline) with its logged future, the plan of that iteration (blue), and the agents
/// as simulated.
pub fn render_simulation_frame(
    s: &Scenario,
    h: &SimulationHistory,
    k: usize,
    o: &RenderOptions,
) -> Result<Image, RenderError> {
    if k >= h.ego.len() {
        return Err(RenderError::Options(format!(
            "iteration {k} is beyond the run's {} iterations",
            h.ego.len()
        )));
    }
    draw(s, h.first_frame + k, Some((h, k)), o)
}

fn draw(
    s: &Scenario,
    frame: usize,
    sim: Option<(&SimulationHistory, usize)>,
    o: &RenderOptions,
) -> Result<Image, RenderError> {
    o.validate()?;
    if frame >= s.frames() {
        return Err(RenderError::Options(format!(
            "frame {frame} is beyond the scenario's {} frames",
            s.frames()
        )));
    }
    let d = crate::vehicle::VehicleParameters::pacifica().rear_axle_to_center;
    let ego = sim.map_or(s.ego[frame], |(h, k)| h.ego[k]);
    let ego_center = ego.center(d);
    let center = o.center.unwrap_or([ego_center.x, ego_center.y]);
    let mut c = Canvas::new(o, center)?;
    let map = &s.map;

    for a in &map.drivable {
        let color = match a.kind {
            AreaKind::PickupDropoff | AreaKind::CarPark => c3(Palette::PICKUP),
            _ => c3(Palette::DRIVABLE),
        };
        c.fill(&a.polygon.vertices, color);
    }
    for cw in &map.crosswalks {
        c.fill(&cw.vertices, rgba(255, 255, 255, 255));
        c.stroke(&cw.vertices, c3(Palette::CROSSWALK), 1.0, None, true);
        // zebra stripes across the crosswalk's long axis
        c.stroke(
            &cw.vertices,
            rgba(150, 150, 150, 120),
            3.0,
            Some((3.0, 3.0)),
            true,
        );
    }
    for l in &map.lanes {
        if l.kind == LaneKind::Lane {
            c.stroke(l.left.points(), c3(Palette::LANE_EDGE), 1.0, None, false);
            c.stroke(l.right.points(), c3(Palette::LANE_EDGE), 1.0, None, false);
        }
        c.stroke(
            l.baseline.points(),
            c3(Palette::BASELINE),
            1.0,
            Some((6.0, 6.0)),
            false,
        );
    }
    for line in &map.lines {
        let (color, w, dash) = match line.kind {
            LineKind::RoadEdge => (c3(Palette::ROAD_EDGE), 1.6, None),
            LineKind::RoadLine => (rgb(240, 240, 240), 1.2, Some((8.0, 6.0))),
            LineKind::SpeedBump => (rgb(230, 200, 60), 2.0, None),
        };
        c.stroke(line.line.points(), color, w, dash, false);
    }
    for sl in &map.stop_lines {
        c.fill(&sl.polygon.vertices, rgb(250, 250, 250));
        c.stroke(&sl.polygon.vertices, rgb(90, 90, 90), 1.0, None, true);
    }
    for t in &s.traffic_lights {
        let Some(color) = light_color(t.states[frame]) else {
            continue;
        };
        for &conn in &map.traffic_lights[t.light as usize].connectors {
            c.stroke(map.lane(conn).baseline.points(), color, 2.5, None, false);
        }
    }

    // Logged ego future (and past) as a line with dots every second.
    let horizon = (o.future_s * 1e6 / s.dt_us as f64).round() as usize;
    let last = frame.saturating_add(horizon).min(s.frames() - 1);
    let future: Vec<Point> = s.ego[frame..=last]
        .iter()
        .map(|e| {
            let p = e.center(d);
            [p.x, p.y]
        })
        .collect();
    c.stroke(&future, rgba(214, 39, 40, 170), 2.5, None, false);
    for p in future.iter().step_by(10).skip(1) {
        c.fill(&circle(*p, 0.35), rgba(214, 39, 40, 200));
    }

    if let Some(plan) = sim.and_then(|(h, k)| h.plans.get(k)) {
        let pts: Vec<Point> = plan
            .states()
            .iter()
            .map(|e| {
                let p = e.center(d);
                [p.x, p.y]
            })
            .collect();
        c.stroke(&pts, rgba(31, 119, 180, 200), 2.0, Some((5.0, 3.0)), false);
    }

    for (i, a) in s.agents.iter().enumerate() {
        let st = sim.map_or(a.states[frame], |(h, k)| h.agents[k][i]);
        if !st.valid {
            continue;
        }
        if a.kind == AgentKind::Pedestrian {
            // a disc of at least 5 px with a heading tick, so that people stand out
            let p = Palette::PEDESTRIAN;
            let r = (0.7f64).max(2.5 / o.pixels_per_meter);
            let centre = [st.x, st.y];
            c.fill(&circle(centre, r), rgba(p.0, p.1, p.2, 230));
            c.stroke(&circle(centre, r), rgb(20, 20, 20), 1.0, None, true);
            let tip = [
                st.x + 1.6 * r * st.heading.cos(),
                st.y + 1.6 * r * st.heading.sin(),
            ];
            c.stroke(&[centre, tip], rgb(20, 20, 20), 1.2, None, false);
            continue;
        }
        let b = OrientedBox::new(Pose::new(st.x, st.y, st.heading), a.length, a.width);
        let base = match a.kind {
            AgentKind::Vehicle => Palette::VEHICLE,
            AgentKind::Pedestrian => Palette::PEDESTRIAN,
            AgentKind::Bicycle => Palette::BICYCLE,
            AgentKind::StaticObject => Palette::STATIC,
        };
        c.draw_box(&b, rgba(base.0, base.1, base.2, 190), rgb(20, 20, 20));
    }
    if sim.is_some() {
        // the logged expert at this time, as a grey outline
        let logged = OrientedBox::new(s.ego[frame].center(d), s.ego_size[0], s.ego_size[1]);
        c.stroke(
            &logged.corners(),
            rgb(90, 90, 90),
            1.5,
            Some((4.0, 3.0)),
            true,
        );
    }
    let ego_box = OrientedBox::new(ego_center, s.ego_size[0], s.ego_size[1]);
    let e = Palette::EGO;
    c.draw_box(&ego_box, rgba(e.0, e.1, e.2, 230), rgb(20, 20, 20));
    Ok(Image { pixmap: c.pixmap })
}

fn circle(p: Point, r: f64) -> Vec<Point> {
    (0..16)
        .map(|i| {
            let a = i as f64 / 16.0 * std::f64::consts::TAU;
            [p[0] + r * a.cos(), p[1] + r * a.sin()]
        })
        .collect()
}

/// Writes an animated GIF of frames `start..end` (every `stride`-th), 10 Hz playback scaled
/// by `stride`.
pub fn render_gif(
    s: &Scenario,
    frames: std::ops::Range<usize>,
    stride: usize,
    o: &RenderOptions,
    path: &Path,
) -> Result<(), RenderError> {
    write_gif(frames.step_by(stride.max(1)), stride, o, path, |f| {
        render_frame(s, f, o)
    })
}

/// Writes an animated GIF of a simulated run (every `stride`-th iteration).
pub fn render_simulation_gif(
    s: &Scenario,
    h: &SimulationHistory,
    stride: usize,
    o: &RenderOptions,
    path: &Path,
) -> Result<(), RenderError> {
    write_gif(
        (0..h.ego.len()).step_by(stride.max(1)),
        stride,
        o,
        path,
        |k| render_simulation_frame(s, h, k, o),
    )
}

fn write_gif(
    items: impl Iterator<Item = usize>,
    stride: usize,
    o: &RenderOptions,
    path: &Path,
    mut frame_of: impl FnMut(usize) -> Result<Image, RenderError>,
) -> Result<(), RenderError> {
    o.validate()?;
    let werr = |m: String| RenderError::Write {
        path: path.display().to_string(),
        message: m,
    };
    let side = |name: &str, v: u32| {
        u16::try_from(v).map_err(|_| {
            RenderError::Options(format!(
                "{name} {v} px: a GIF frame is at most {} px",
                u16::MAX
            ))
        })
    };
    let (w, h) = (side("width", o.width)?, side("height", o.height)?);
    let stride = stride.max(1);
    // centiseconds per frame
    let delay = stride
        .checked_mul(10)
        .and_then(|d| u16::try_from(d).ok())
        .ok_or_else(|| {
            RenderError::Options(format!(
                "stride {stride}: a GIF frame lasts at most {} steps",
                u16::MAX / 10
            ))
        })?;
    let mut bytes = Vec::new();
    {
        let mut enc = gif::Encoder::new(&mut bytes, w, h, &[]).map_err(|e| werr(e.to_string()))?;
        enc.set_repeat(gif::Repeat::Infinite)
            .map_err(|e| werr(e.to_string()))?;
        for f in items {
            let img = frame_of(f)?;
            let mut rgba: Vec<u8> = img
                .pixmap
                .pixels()
                .iter()
                .flat_map(|p| {
                    let c = p.demultiply();
                    [c.red(), c.green(), c.blue(), 255]
                })
                .collect();
            let mut frame = gif::Frame::from_rgba_speed(w, h, &mut rgba, 10);
            frame.delay = delay;
            enc.write_frame(&frame).map_err(|e| werr(e.to_string()))?;
        }
    }
    crate::scenario::write_atomic_bytes(path, &bytes).map_err(|e| werr(e.to_string()))
}
