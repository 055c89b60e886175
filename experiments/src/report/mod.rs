//! `gapsim report DIR`: a static scenario browser of a `gapsim simulate --out DIR` run.
//!
//! `index.html` holds the run's configuration and score, a table per scenario type (count,
//! score, each metric's mean) and a sortable table with one row per scenario; a scenario
//! with a replay (`simulate --record`) links to its page, `scenarios/NAME.html`, which
//! plays the run on a canvas with its metric series beneath. Every page is self-contained
//! (styles, scripts and the replay inline): it opens from the file system, no server.

use crate::suite_run::replay_file_name;
use anyhow::{bail, Context, Result};
use clap::Args;
use gapsim_env::replay::Replay;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

const STYLE: &str = include_str!("style.css");
const TABLE_JS: &str = include_str!("table.js");
const PLAYER_JS: &str = include_str!("player.js");

/// Arguments of `gapsim report`.
#[derive(Args)]
pub struct ReportArgs {
    /// A `gapsim simulate --out` folder (scenarios.csv and summary.json).
    run: PathBuf,
    /// The run's replays (`simulate --record DIR`; default: RUN/record when it exists).
    #[arg(long)]
    record: Option<PathBuf>,
    /// Where to write the pages (default: RUN/report).
    #[arg(long)]
    out: Option<PathBuf>,
}

/// One row of scenarios.csv.
struct Row {
    name: String,
    scenario_type: String,
    metrics: Vec<Option<f64>>,
    score: Option<f64>,
    error: String,
}

/// The fields of one CSV line (double quotes around fields that hold commas or quotes).
fn csv_fields(line: &str) -> Vec<String> {
    let mut fields = vec![String::new()];
    let mut quoted = false;
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        let field = fields.last_mut().expect("one field at least");
        match (c, quoted) {
            ('"', true) if chars.peek() == Some(&'"') => {
                chars.next();
                field.push('"');
            }
            ('"', _) => quoted = !quoted,
            (',', false) => fields.push(String::new()),
            (c, _) => field.push(c),
        }
    }
    fields
}

/// scenarios.csv: the metric names and the rows.
fn read_rows(path: &Path) -> Result<(Vec<String>, Vec<Row>)> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut lines = text.lines();
    let header = csv_fields(lines.next().unwrap_or_default());
    let n = header.len();
    if n < 4 || header[0] != "scenario" || header[1] != "scenario_type" || header[n - 1] != "error"
    {
        bail!(
            "{}: not a gapsim scenarios.csv (expected scenario,scenario_type,METRICS...,score,error)",
            path.display()
        );
    }
    let metric_names = header[2..n - 2].to_vec();
    let mut rows = Vec::new();
    for (i, line) in lines.enumerate() {
        let f = csv_fields(line);
        if f.len() != n {
            bail!(
                "{}: line {} has {} fields, the header {n}",
                path.display(),
                i + 2,
                f.len()
            );
        }
        let number = |s: &str| -> Result<Option<f64>> {
            if s.is_empty() {
                return Ok(None);
            }
            s.parse().map(Some).with_context(|| {
                format!("{}: line {}: '{s}' is not a number", path.display(), i + 2)
            })
        };
        rows.push(Row {
            name: f[0].clone(),
            scenario_type: f[1].clone(),
            metrics: f[2..n - 2]
                .iter()
                .map(|s| number(s))
                .collect::<Result<_>>()?,
            score: number(&f[n - 2])?,
            error: f[n - 1].clone(),
        });
    }
    Ok((metric_names, rows))
}

/// Text for HTML element content and attribute values.
fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// JSON for a `<script>` element: `</` cannot close it early.
fn script_json(json: &str) -> String {
    json.replace("</", "<\\/")
}

fn cell(x: Option<f64>) -> String {
    match x {
        Some(v) => {
            let class = if v < 0.5 {
                " class=\"low\""
            } else if v < 0.9 {
                " class=\"mid\""
            } else {
                ""
            };
            format!("<td{class}>{v:.3}</td>")
        }
        None => "<td></td>".into(),
    }
}

fn page(title: &str, body: &str, script: &str) -> String {
    format!(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>{}</title>\n<style>\n{STYLE}</style>\n</head>\n<body>\n{body}\n<script>\n{script}</script>\n</body>\n</html>\n",
        escape(title)
    )
}

/// `gapsim report`.
pub fn report(args: ReportArgs) -> Result<ExitCode> {
    let summary_path = args.run.join("summary.json");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary_path).with_context(|| {
            format!(
                "cannot read {} (a gapsim simulate --out folder?)",
                summary_path.display()
            )
        })?)
        .with_context(|| format!("{}: not JSON", summary_path.display()))?;
    let (metric_names, rows) = read_rows(&args.run.join("scenarios.csv"))?;
    let record = args.record.clone().or_else(|| {
        let default = args.run.join("record");
        default.is_dir().then_some(default)
    });
    if let Some(r) = &record {
        if !r.is_dir() {
            bail!("--record {}: not a folder", r.display());
        }
    }
    let out = args.out.clone().unwrap_or_else(|| args.run.join("report"));
    let pages = out.join("scenarios");
    std::fs::create_dir_all(&pages)
        .with_context(|| format!("cannot create {}", pages.display()))?;

    // one page per scenario with a replay
    let mut linked = 0;
    let mut links = BTreeMap::new();
    if let Some(dir) = &record {
        for row in &rows {
            let file = dir.join(replay_file_name(&row.name));
            if !file.is_file() {
                continue;
            }
            let text = std::fs::read_to_string(&file)
                .with_context(|| format!("cannot read {}", file.display()))?;
            let replay: Replay = serde_json::from_str(&text)
                .with_context(|| format!("{}: not a {} replay", file.display(), Replay::FORMAT))?;
            if replay.format != Replay::FORMAT || replay.ego.x.is_empty() {
                bail!(
                    "{}: format '{}', expected {} with at least one frame",
                    file.display(),
                    replay.format,
                    Replay::FORMAT
                );
            }
            let name = replay_file_name(&row.name).replace(".json", ".html");
            let body = format!(
                "<p><a href=\"../index.html\">all scenarios</a></p>\n<h1>{}</h1>\n<div class=\"config\">{} &middot; planner {} &middot; tracker {} &middot; {} vehicle &middot; {} agents &middot; score {:.3}</div>\n\
                 <div class=\"controls\"><button id=\"play\">play</button><input id=\"frame\" type=\"range\" min=\"0\" value=\"0\"><span id=\"time\"></span>\
                 <label>zoom <input id=\"zoom\" type=\"range\" min=\"1\" max=\"20\" value=\"6\"></label></div>\n\
                 <div class=\"legend\"><span><i style=\"background:rgba(214,39,40,0.9)\"></i>ego</span><span><i style=\"background:rgba(214,39,40,0.55)\"></i>logged expert (dashed box: now)</span>\
                 <span><i style=\"background:rgba(31,119,180,0.9)\"></i>plan</span><span><i style=\"background:rgba(31,119,180,0.75)\"></i>vehicles</span></div>\n\
                 <div class=\"player\"><canvas id=\"view\" width=\"640\" height=\"540\"></canvas><div id=\"series\" class=\"series\"></div></div>",
                escape(&row.name),
                escape(&row.scenario_type),
                escape(&replay.labels.planner),
                escape(&replay.labels.tracker),
                escape(&replay.labels.vehicle_model),
                escape(&replay.labels.agents),
                replay.score,
            );
            let script = format!("const REPLAY = {};\n{PLAYER_JS}", script_json(&text));
            let path = pages.join(&name);
            gapsim_env::atomic_file::write(&path, page(&row.name, &body, &script).as_bytes())
                .with_context(|| format!("cannot write {}", path.display()))?;
            links.insert(row.name.clone(), format!("scenarios/{name}"));
            linked += 1;
        }
    }

    let config = &summary["config"];
    let text = |v: &serde_json::Value| v.as_str().unwrap_or("?").to_owned();
    let kind = summary["score_kind"].as_str().unwrap_or("score");
    let mut body = format!(
        "<h1>{} on {}</h1>\n<div class=\"config\">planner {} &middot; tracker {} &middot; {} vehicle &middot; {} agents &middot; {} scenarios ({} failed) &middot; <b>{kind} {:.2}</b></div>\n",
        escape(&text(&config["planner"])),
        escape(&text(&config["suite"])),
        escape(&text(&config["planner"])),
        escape(&text(&config["tracker"])),
        escape(&text(&config["vehicle_model"])),
        escape(&text(&config["agents"])),
        rows.len(),
        rows.iter().filter(|r| !r.error.is_empty()).count(),
        summary["final_score"].as_f64().unwrap_or(f64::NAN),
    );
    let head: String = metric_names
        .iter()
        .map(|m| format!("<th>{}</th>", escape(m)))
        .collect();

    // per type: count, score, metric means
    let mut types: BTreeMap<&str, Vec<&Row>> = BTreeMap::new();
    for r in &rows {
        types.entry(&r.scenario_type).or_default().push(r);
    }
    let _ = write!(
        body,
        "<h2>By scenario type</h2>\n<table class=\"sortable\" id=\"types\"><thead><tr><th class=\"name\">type</th><th>count</th><th>{kind}</th>{head}</tr></thead><tbody>\n"
    );
    let mean = |rs: &[&Row], f: &dyn Fn(&Row) -> Option<f64>| -> Option<f64> {
        let v: Vec<f64> = rs.iter().filter_map(|r| f(r)).collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    };
    for (t, rs) in &types {
        let score =
            100.0 * rs.iter().map(|r| r.score.unwrap_or(0.0)).sum::<f64>() / rs.len() as f64;
        let _ = write!(
            body,
            "<tr><td class=\"type\">{}</td><td>{}</td><td>{score:.2}</td>",
            escape(t),
            rs.len()
        );
        for j in 0..metric_names.len() {
            body.push_str(&cell(mean(rs, &|r| r.metrics.get(j).copied().flatten())));
        }
        body.push_str("</tr>\n");
    }
    body.push_str("</tbody></table>\n");

    let _ = write!(
        body,
        "<h2>Scenarios</h2>\n<p>Click a column to sort; a linked scenario plays its run.</p>\n<table class=\"sortable\" id=\"scenarios\"><thead><tr><th class=\"name\">scenario</th><th class=\"name\">type</th><th>score</th>{head}<th class=\"name\">error</th></tr></thead><tbody>\n"
    );
    for r in &rows {
        let name = match links.get(&r.name) {
            Some(href) => format!("<a href=\"{}\">{}</a>", escape(href), escape(&r.name)),
            None => escape(&r.name),
        };
        let _ = write!(
            body,
            "<tr><td class=\"name\">{name}</td><td class=\"type\">{}</td>{}",
            escape(&r.scenario_type),
            cell(r.score)
        );
        for m in &r.metrics {
            body.push_str(&cell(*m));
        }
        let _ = writeln!(body, "<td class=\"name\">{}</td></tr>", escape(&r.error));
    }
    body.push_str("</tbody></table>\n");
    let index = out.join("index.html");
    gapsim_env::atomic_file::write(&index, page("gapsim report", &body, TABLE_JS).as_bytes())
        .with_context(|| format!("cannot write {}", index.display()))?;
    println!(
        "wrote {} ({} scenarios, {linked} with a replay)",
        index.display(),
        rows.len()
    );
    Ok(ExitCode::SUCCESS)
}
