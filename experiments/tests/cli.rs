//! The command line on good and bad input: exit codes, messages, no panics.

use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn gapsim() -> Command {
    Command::new(env!("CARGO_BIN_EXE_gapsim"))
}

fn scratch_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("gapsim-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A valid case: 6 m/s straight line for 3 s, 20 steps.
fn straight_case() -> Value {
    let n = 31;
    let t: Vec<f64> = (0..n).map(|k| k as f64 * 0.1).collect();
    let x: Vec<f64> = t.iter().map(|t| 6.0 * t).collect();
    let zeros = vec![0.0; n];
    let six = vec![6.0; n];
    json!({
        "format": "gapsim-tracker-case/1", "name": "straight", "dt": 0.1, "steps": 20, "horizon_s": 8.0,
        "initial_state": {"t": 0.0, "x": 0.0, "y": 0.3, "heading": 0.0, "vx": 6.0, "vy": 0.0, "ax": 0.0, "ay": 0.0,
                          "steering_angle": 0.0, "steering_rate": 0.0, "yaw_rate": 0.0, "yaw_accel": 0.0},
        "reference": {"t": t, "x": x, "y": zeros, "heading": zeros, "vx": six, "vy": zeros, "ax": zeros,
                      "ay": zeros, "steering_angle": zeros}
    })
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// Runs `gapsim track` on `text` and returns (success, stderr).
fn track_text(dir: &Path, text: &str) -> (bool, String) {
    let p = write(dir, "case.json", text);
    let out = gapsim()
        .args(["track", p.to_str().unwrap(), "--controller", "lqr"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!stderr.contains("panicked"), "panic: {stderr}");
    (out.status.success(), stderr)
}

#[test]
fn track_writes_a_result_in_the_expected_format() {
    let d = scratch_dir("ok");
    let p = write(&d, "case.json", &straight_case().to_string());
    for controller in ["lqr", "ilqr", "perfect"] {
        let out_path = d.join(format!("{controller}.json"));
        let status = gapsim()
            .args([
                "track",
                p.to_str().unwrap(),
                "--controller",
                controller,
                "--out",
            ])
            .arg(&out_path)
            .status()
            .unwrap();
        assert!(status.success());
        let r: Value = serde_json::from_str(&std::fs::read_to_string(&out_path).unwrap()).unwrap();
        assert_eq!(r["format"], "gapsim-tracker-result/1");
        assert_eq!(r["controller"], controller);
        let y = r["states"]["y"].as_array().unwrap();
        assert_eq!(y.len(), 21);
        // starts 0.3 m off the line; every controller reduces the offset
        let last = y.last().unwrap().as_f64().unwrap().abs();
        assert!(last < 0.3, "{controller}: {last}");
    }
}

#[test]
fn dynamic_model_and_actuator_options_run() {
    let d = scratch_dir("dyn");
    let p = write(&d, "case.json", &straight_case().to_string());
    let out = gapsim()
        .args([
            "track",
            p.to_str().unwrap(),
            "--controller",
            "lqr",
            "--vehicle-model",
            "dynamic",
        ])
        .args([
            "--actuator-delay",
            "2",
            "--max-accel",
            "2.0",
            "--max-steering-rate",
            "0.5",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(r["states"]["x"].as_array().unwrap().len(), 21);
}

/// A delay beyond 50 steps (5 s) is refused before the delay line is allocated (the largest
/// `usize` used to overflow its capacity).
#[test]
fn actuator_delay_is_bounded() {
    let d = scratch_dir("delay");
    let p = write(&d, "case.json", &straight_case().to_string());
    for delay in ["51", "18446744073709551615"] {
        let out = gapsim()
            .args(["track", p.to_str().unwrap(), "--controller", "lqr"])
            .args(["--actuator-delay", delay])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{delay}");
        assert!(
            err.contains("--actuator-delay")
                && err.contains(&format!(
                    "`delay_steps` must be at most 50 (5 s at 10 Hz), got {delay}"
                ))
                && !err.contains("panicked"),
            "{err}"
        );
    }
}

#[test]
fn malformed_case_names_the_missing_field() {
    let d = scratch_dir("missing");
    let mut c = straight_case();
    c["reference"].as_object_mut().unwrap().remove("heading");
    let (ok, err) = track_text(&d, &c.to_string());
    assert!(!ok);
    assert!(err.contains("heading"), "{err}");
    let (ok, err) = track_text(&d, "{ not json");
    assert!(!ok);
    assert!(err.contains("case.json"), "{err}");
}

#[test]
fn nan_values_name_the_field_and_index() {
    let d = scratch_dir("nan");
    let text =
        straight_case()
            .to_string()
            .replacen("\"x\":[0.0,0.6000000000000001", "\"x\":[0.0,NaN", 1);
    assert!(text.contains("NaN"), "fixture did not get its NaN");
    let (ok, err) = track_text(&d, &text);
    assert!(!ok);
    assert!(
        err.contains("reference.x[1]") && err.contains("finite"),
        "{err}"
    );
    let mut c = straight_case();
    c["initial_state"]["vx"] = Value::Null;
    let (ok, err) = track_text(&d, &c.to_string());
    assert!(!ok);
    assert!(err.contains("initial_state.vx"), "{err}");
}

#[test]
fn non_increasing_timestamps_are_rejected() {
    let d = scratch_dir("time");
    let mut c = straight_case();
    c["reference"]["t"][5] = json!(0.3);
    let (ok, err) = track_text(&d, &c.to_string());
    assert!(!ok);
    assert!(
        err.contains("reference.t[5]") && err.contains("increase"),
        "{err}"
    );
}

#[test]
fn reference_must_cover_the_current_time_and_all_steps() {
    let d = scratch_dir("cover");
    let mut c = straight_case();
    c["initial_state"]["t"] = json!(-0.5);
    let (ok, err) = track_text(&d, &c.to_string());
    assert!(!ok);
    assert!(
        err.contains("reference.t[0]") && err.contains("cover"),
        "{err}"
    );
    let mut c = straight_case();
    c["steps"] = json!(40);
    let (ok, err) = track_text(&d, &c.to_string());
    assert!(!ok);
    assert!(
        err.contains("steps") && err.contains("ends at 3 s"),
        "{err}"
    );
}

#[test]
fn unknown_names_are_rejected() {
    let d = scratch_dir("names");
    let p = write(&d, "case.json", &straight_case().to_string());
    let out = gapsim()
        .args(["track", p.to_str().unwrap(), "--controller", "pid"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown --controller 'pid'"));
    let out = gapsim()
        .args([
            "track",
            p.to_str().unwrap(),
            "--controller",
            "lqr",
            "--vehicle-model",
            "truck",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--vehicle-model 'truck'"));
    let out = gapsim()
        .args(["track", "/nonexistent/case.json", "--controller", "lqr"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/case.json"));
}

#[test]
fn conformance_fails_on_a_mismatch() {
    let d = scratch_dir("mismatch");
    write(&d, "straight.json", &straight_case().to_string());
    // Produce the true result, then shift one step by 1 mm: must be reported as a mismatch.
    let out = gapsim()
        .args([
            "track",
            d.join("straight.json").to_str().unwrap(),
            "--controller",
            "lqr",
        ])
        .output()
        .unwrap();
    let mut r: Value = serde_json::from_slice(&out.stdout).unwrap();
    write(&d, "straight.lqr.expected.json", &r.to_string());
    let ok = gapsim()
        .args(["conformance", d.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stdout)
    );
    let x7 = r["states"]["x"][7].as_f64().unwrap();
    r["states"]["x"][7] = json!(x7 + 1e-3);
    write(&d, "straight.lqr.expected.json", &r.to_string());
    let bad = gapsim()
        .args(["conformance", d.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    let stdout = String::from_utf8_lossy(&bad.stdout);
    assert!(
        stdout.contains("MISMATCH") && stdout.contains("0 of 1"),
        "{stdout}"
    );
}

fn womd_fixture() -> PathBuf {
    std::env::var_os("GAPSIM_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared"))
        .join("womd_dev/test.json")
}

#[test]
fn import_info_and_render_the_womd_fixture() {
    let d = scratch_dir("womd");
    let out = gapsim()
        .args([
            "import-womd",
            womd_fixture().to_str().unwrap(),
            "--out",
            d.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let scenario = d.join("womd_1c365f15b70ebdbf.json");
    let info = gapsim()
        .args(["scenario", "info"])
        .arg(&scenario)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&info.stdout);
    assert!(
        text.contains("77 iterations") && text.contains("22 vehicles, 2 pedestrians"),
        "{text}"
    );
    let png = d.join("frame.png");
    let r = gapsim()
        .arg("render")
        .arg(&scenario)
        .args(["--t", "2.5", "--size", "300", "--out"])
        .arg(&png)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[1..4], b"PNG");
    // IHDR width and height (big endian) at bytes 16..24
    assert_eq!(u32::from_be_bytes(bytes[16..20].try_into().unwrap()), 300);
    let bad = gapsim()
        .arg("render")
        .arg(&scenario)
        .args(["--t", "50"])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("outside the scenario"));
    // a simulated run of another planner, and a planner that does not exist
    let run_png = d.join("idm.png");
    let r = gapsim()
        .arg("render")
        .arg(&scenario)
        .args([
            "--tracker",
            "lqr",
            "--planner",
            "idm",
            "--t",
            "2.5",
            "--size",
            "300",
        ])
        .arg("--out")
        .arg(&run_png)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert_eq!(&std::fs::read(&run_png).unwrap()[1..4], b"PNG");
    let bad = gapsim()
        .arg("render")
        .arg(&scenario)
        .args(["--tracker", "lqr", "--planner", "oracle"])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("unknown --planner 'oracle'"));
}

#[test]
fn simulate_scores_a_scenario_and_writes_its_tables() {
    let d = scratch_dir("simulate");
    let out = gapsim()
        .args([
            "import-womd",
            womd_fixture().to_str().unwrap(),
            "--out",
            d.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(out.status.success());
    let scenario = d.join("womd_1c365f15b70ebdbf.json");
    let res = d.join("res");
    let run = gapsim()
        .arg("simulate")
        .arg("--suite")
        .arg(&scenario)
        .args(["--tracker", "perfect", "--out"])
        .arg(&res)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    assert!(stdout.contains("final score"), "{stdout}");
    let csv = std::fs::read_to_string(res.join("scenarios.csv")).unwrap();
    let header = csv.lines().next().unwrap();
    assert!(
        header.starts_with("scenario,scenario_type,no_ego_at_fault_collisions,"),
        "{header}"
    );
    assert!(header.ends_with(",score,error"), "{header}");
    assert_eq!(csv.lines().count(), 2);
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(res.join("summary.json")).unwrap()).unwrap();
    let score = summary["final_score"].as_f64().unwrap();
    assert!((0.0..=100.0).contains(&score));
    assert_eq!(summary["config"]["tracker"], "perfect");
    for (flag, value, message) in [
        ("--tracker", "pid", "unknown --tracker 'pid'"),
        ("--planner", "oracle", "unknown --planner 'oracle'"),
        ("--agents", "ghosts", "unknown agents 'ghosts'"),
        ("--vehicle-model", "boat", "unknown --vehicle-model 'boat'"),
        (
            "--torch-threads",
            "0",
            "--torch-threads 0: expected at least 1",
        ),
    ] {
        let bad = gapsim()
            .arg("simulate")
            .arg("--suite")
            .arg(&scenario)
            .args([flag, value])
            .output()
            .unwrap();
        assert!(!bad.status.success());
        assert!(
            String::from_utf8_lossy(&bad.stderr).contains(message),
            "{flag}"
        );
    }
    let bad = gapsim()
        .args(["simulate", "--suite", "no-such-suite"])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("neither a file nor a suite name"));
}

/// Imports the WOMD fixture into `d` and returns the scenario file.
fn womd_scenario(d: &Path) -> PathBuf {
    let out = gapsim()
        .args(["import-womd", womd_fixture().to_str().unwrap(), "--out"])
        .arg(d)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    d.join("womd_1c365f15b70ebdbf.json")
}

/// Bad render options (an image too large to allocate or too small, a non-finite time) are
/// errors naming the argument, before the scenario is loaded; a scenario with a negative
/// ego box is an error naming `ego_size` (it used to simulate and score).
#[test]
fn bad_render_options_and_scenario_values_are_named() {
    let d = scratch_dir("render-bad");
    let scenario = womd_scenario(&d);
    let png = d.join("bad.png");
    for (args, message) in [
        (
            &["--size", "200000"][..],
            "--size 200000 --scale 8: render: width 200000 px: expected 16 to 8192 px",
        ),
        (&["--size", "8"], "--size 8 --scale 8: render: width 8 px"),
        (&["--size", "200000", "--gif"], "--size 200000"),
        (
            &["--scale", "0"],
            "--size 800 --scale 0: render: pixels_per_meter 0",
        ),
        (&["--t", "NaN"], "--t NaN: expected a finite time"),
        (&["--t", "inf"], "--t inf: expected a finite time"),
        (
            &["--tracker", "perfect", "--t", "NaN"],
            "--t NaN: expected a finite time",
        ),
    ] {
        let out = gapsim()
            .arg("render")
            .arg(&scenario)
            .args(args)
            .arg("--out")
            .arg(&png)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?}");
        assert!(
            err.contains(message) && !err.contains("panicked"),
            "{args:?}: {err}"
        );
    }
    assert!(!png.exists());

    let mut s: Value = serde_json::from_str(&std::fs::read_to_string(&scenario).unwrap()).unwrap();
    s["ego_size"] = json!([-5.0, 2.3]);
    let bad = write(&d, "negative.json", &s.to_string());
    for command in [&["scenario", "info"][..], &["simulate", "--suite"]] {
        let out = gapsim().args(command).arg(&bad).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{command:?}");
        assert!(
            err.contains("negative.json") && err.contains("ego_size"),
            "{command:?}: {err}"
        );
    }
}

/// `train-adapter` on one scenario with a tiny network: 6 updates of 4 envs x 64 steps.
fn train(d: &Path, scenario: &Path, out: &str, extra: &[&str]) -> std::process::Output {
    train_command(d, scenario, out, extra).output().unwrap()
}

/// The command of [`train`], to run as the caller wants.
fn train_command(d: &Path, scenario: &Path, out: &str, extra: &[&str]) -> Command {
    let ppo = write(
        d,
        "ppo.json",
        r#"{"num_steps": 64, "num_minibatches": 2, "update_epochs": 2, "hidden": [16, 16]}"#,
    );
    let mut c = gapsim();
    c.arg("train-adapter")
        .arg("--suite")
        .arg(scenario)
        .args([
            "--steps",
            "1536",
            "--num-envs",
            "4",
            "--checkpoint-every",
            "4",
            "--ppo",
        ])
        .arg(&ppo)
        .arg("--out")
        .arg(d.join(out))
        .args(extra);
    c
}

/// Runs `gapsim imitation-gap --suites SCENARIO ARGS --out OUT`, checks that it succeeded
/// and returns its imitation_gap.csv.
fn imitation_gap(scenario: &Path, args: &[String], out: &Path) -> String {
    let gap = gapsim()
        .arg("imitation-gap")
        .arg("--suites")
        .arg(scenario)
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    assert!(
        gap.status.success(),
        "{}",
        String::from_utf8_lossy(&gap.stderr)
    );
    std::fs::read_to_string(out.join("imitation_gap.csv")).unwrap()
}

/// The log without its wall-clock columns (the only ones that differ between runs).
fn log_without_timings(path: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(path).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let keep: Vec<usize> = (0..header.len())
        .filter(|&i| !matches!(header[i], "rollout_s" | "optimise_s" | "steps_per_s"))
        .collect();
    text.lines()
        .map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            keep.iter().map(|&i| cells[i]).collect::<Vec<_>>().join(",")
        })
        .collect()
}

/// Runs `command`, and as soon as `progress` (a file the run rewrites as it goes) holds more
/// than `lines` lines, kills it with SIGKILL; it must still be running then.
fn kill_when(mut command: Command, progress: &Path, lines: usize) {
    let mut child = command
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let start = Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            panic!("the run ended ({status}) before it could be killed");
        }
        let n = std::fs::read_to_string(progress).map_or(0, |t| t.lines().count());
        if n > lines {
            break;
        }
        assert!(
            start.elapsed() < Duration::from_secs(600),
            "{} never grew past {lines} lines",
            progress.display()
        );
        std::thread::sleep(Duration::from_millis(1));
    }
    child.kill().unwrap(); // SIGKILL
    let status = child.wait().unwrap();
    assert!(!status.success(), "killed, yet {status}");
}

/// `train-adapter` killed with SIGKILL mid-run (checkpointing after every update, so that
/// the kill falls into a checkpoint write or between two) resumes with `--resume` to the
/// checkpoint and the log of the uninterrupted run.
#[test]
fn train_adapter_killed_with_sigkill_resumes_to_the_uninterrupted_run() {
    let d = scratch_dir("train-kill");
    let scenario = womd_scenario(&d);
    let ppo = write(
        &d,
        "ppo.json",
        r#"{"num_steps": 64, "num_minibatches": 2, "update_epochs": 2, "hidden": [16, 16]}"#,
    );
    let command = |out: &str, resume: bool| {
        let mut c = gapsim();
        c.arg("train-adapter")
            .arg("--suite")
            .arg(&scenario)
            .args([
                "--steps",
                "12288",
                "--num-envs",
                "4",
                "--checkpoint-every",
                "1",
            ])
            .arg("--ppo")
            .arg(&ppo)
            .arg("--out")
            .arg(d.join(out));
        if resume {
            c.arg("--resume");
        }
        c
    };
    let straight = command("straight", false).output().unwrap();
    assert!(
        straight.status.success(),
        "{}",
        String::from_utf8_lossy(&straight.stderr)
    );
    // killed once the 4th of 48 updates is logged
    kill_when(command("killed", false), &d.join("killed/log.csv"), 4);
    let rest = command("killed", true).output().unwrap();
    assert!(
        rest.status.success(),
        "{}",
        String::from_utf8_lossy(&rest.stderr)
    );
    let (a, b) = (d.join("straight"), d.join("killed"));
    assert_eq!(
        std::fs::read(a.join("checkpoint.safetensors")).unwrap(),
        std::fs::read(b.join("checkpoint.safetensors")).unwrap(),
        "the resumed checkpoint differs from the uninterrupted one"
    );
    let log = log_without_timings(&a.join("log.csv"));
    assert_eq!(log.len(), 1 + 48, "header + 48 updates");
    assert_eq!(log, log_without_timings(&b.join("log.csv")));
}

#[test]
fn train_adapter_resumes_to_the_uninterrupted_run_and_drives_as_a_tracker() {
    let d = scratch_dir("train");
    let scenario = womd_scenario(&d);
    let straight = train(&d, &scenario, "straight", &[]);
    assert!(
        straight.status.success(),
        "{}",
        String::from_utf8_lossy(&straight.stderr)
    );
    let first = train(&d, &scenario, "resumed", &["--stop-after", "2"]);
    assert!(
        first.status.success(),
        "{}",
        String::from_utf8_lossy(&first.stderr)
    );
    assert!(String::from_utf8_lossy(&first.stdout).contains("resume with --resume"));
    // the same --out without --resume is refused; with other arguments too
    let again = train(&d, &scenario, "resumed", &[]);
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("pass --resume"));
    let other = train(&d, &scenario, "resumed", &["--resume", "--seed", "9"]);
    assert!(!other.status.success());
    assert!(String::from_utf8_lossy(&other.stderr).contains("the arguments differ"));
    let rest = train(&d, &scenario, "resumed", &["--resume"]);
    assert!(
        rest.status.success(),
        "{}",
        String::from_utf8_lossy(&rest.stderr)
    );

    let (a, b) = (d.join("straight"), d.join("resumed"));
    assert_eq!(
        std::fs::read(a.join("checkpoint.safetensors")).unwrap(),
        std::fs::read(b.join("checkpoint.safetensors")).unwrap(),
        "resumed checkpoint differs from the uninterrupted one"
    );
    let log = log_without_timings(&a.join("log.csv"));
    assert_eq!(log.len(), 7, "header + 6 updates");
    assert_eq!(log, log_without_timings(&b.join("log.csv")));
    assert!(a.join("learning_curve.png").is_file());

    // the checkpoint drives simulate and the imitation-gap table
    let ckpt = a.join("checkpoint.safetensors");
    let sim = gapsim()
        .arg("simulate")
        .arg("--suite")
        .arg(&scenario)
        .arg("--tracker")
        .arg(format!("rl:{}", ckpt.display()))
        .output()
        .unwrap();
    assert!(
        sim.status.success(),
        "{}",
        String::from_utf8_lossy(&sim.stderr)
    );
    assert!(String::from_utf8_lossy(&sim.stdout).contains("tracker rl-adapter"));
    let csv = imitation_gap(
        &scenario,
        &[
            "--adapter".into(),
            ckpt.display().to_string(),
            "--no-dynamic".into(),
        ],
        &d.join("gap"),
    );
    assert!(
        csv.starts_with(
            "planner,suite,agents,vehicle_model,tracker,score,failed,no_ego_at_fault_collisions,"
        ),
        "{csv}"
    );
    // perfect, lqr, ilqr, rl-adapter x (log, idm agents)
    assert_eq!(csv.lines().count(), 1 + 8, "{csv}");
    assert!(d.join("gap/imitation_gap.png").is_file());

    // bad checkpoints: missing, corrupt
    for (path, message) in [
        (d.join("missing.safetensors"), "missing.safetensors"),
        (
            write(&d, "corrupt.safetensors", "not a checkpoint"),
            "not a valid safetensors file",
        ),
    ] {
        let bad = gapsim()
            .arg("simulate")
            .arg("--suite")
            .arg(&scenario)
            .arg("--tracker")
            .arg(format!("rl:{}", path.display()))
            .output()
            .unwrap();
        assert!(!bad.status.success());
        let err = String::from_utf8_lossy(&bad.stderr);
        assert!(err.contains(message) && !err.contains("panicked"), "{err}");
    }
}

/// `gapsim simulate` of `scenario` behind the PlanTF checkpoint `ckpt` with perfect tracking
/// into `out`; returns its scenarios.csv (the plans, as scores).
fn perfect_tracking_plans(scenario: &Path, ckpt: &Path, out: &Path) -> String {
    let o = gapsim()
        .args(["simulate", "--suite"])
        .arg(scenario)
        .arg("--planner")
        .arg(format!("plantf:{}", ckpt.display()))
        .args(["--tracker", "perfect", "--out"])
        .arg(out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    std::fs::read_to_string(out.join("scenarios.csv")).unwrap()
}

/// `train-planner` killed with SIGKILL mid-run (a checkpoint after every epoch) resumes with
/// `--resume` to the uninterrupted run: the same log (less timings) and the same plans.
#[test]
fn train_planner_killed_with_sigkill_resumes_to_the_uninterrupted_run() {
    let d = scratch_dir("train-planner-kill");
    let scenario = womd_scenario(&d);
    let config = write(
        &d,
        "plantf.json",
        r#"{"model": {"dim": 16, "encoder_depth": 1, "num_heads": 2, "num_modes": 2},
            "epochs": 12, "batch_size": 4, "sample_every": 3, "val_fraction": 0.0}"#,
    );
    let command = |out: &str, resume: bool| {
        let mut c = gapsim();
        c.arg("train-planner")
            .arg("--suite")
            .arg(&scenario)
            .arg("--config")
            .arg(&config)
            .args(["--torch-threads", "1", "--out"])
            .arg(d.join(out));
        if resume {
            c.arg("--resume");
        }
        c
    };
    let straight = command("straight", false).output().unwrap();
    assert!(
        straight.status.success(),
        "{}",
        String::from_utf8_lossy(&straight.stderr)
    );
    // killed once the 3rd of 12 epochs is logged
    kill_when(command("killed", false), &d.join("killed/log.csv"), 3);
    let rest = command("killed", true).output().unwrap();
    assert!(
        rest.status.success(),
        "{}",
        String::from_utf8_lossy(&rest.stderr)
    );
    let epoch_log = |dir: &str| {
        let text = std::fs::read_to_string(d.join(dir).join("log.csv")).unwrap();
        let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
        let keep: Vec<usize> = (0..header.len())
            .filter(|&i| !header[i].ends_with("_s") && !header[i].contains("per_s"))
            .collect();
        text.lines()
            .map(|l| {
                let cells: Vec<&str> = l.split(',').collect();
                keep.iter().map(|&i| cells[i]).collect::<Vec<_>>().join(",")
            })
            .collect::<Vec<_>>()
    };
    let log = epoch_log("straight");
    assert_eq!(log.len(), 1 + 12, "header + 12 epochs: {log:?}");
    assert_eq!(log, epoch_log("killed"));
    let plan = |dir: &str| {
        perfect_tracking_plans(
            &scenario,
            &d.join(dir).join("checkpoint.safetensors"),
            &d.join(format!("sim-{dir}")),
        )
    };
    assert_eq!(plan("straight"), plan("killed"));
}

/// `train-planner` on one scenario with a tiny PlanTF, resumed; the checkpoint then plans in
/// `simulate` and is the frozen planner of `train-adapter`; a bad planner file is named.
#[test]
fn train_planner_resumes_and_its_checkpoint_plans_everywhere() {
    let d = scratch_dir("train-planner");
    let scenario = womd_scenario(&d);
    let config = write(
        &d,
        "plantf.json",
        r#"{"model": {"dim": 16, "encoder_depth": 1, "num_heads": 2, "num_modes": 2},
            "epochs": 2, "batch_size": 4, "sample_every": 3, "val_fraction": 0.0}"#,
    );
    let run = |out: &str, extra: &[&str]| {
        gapsim()
            .arg("train-planner")
            .arg("--suite")
            .arg(&scenario)
            .arg("--config")
            .arg(&config)
            .args(["--torch-threads", "1", "--out"])
            .arg(d.join(out))
            .args(extra)
            .output()
            .unwrap()
    };
    let straight = run("straight", &[]);
    assert!(
        straight.status.success(),
        "{}",
        String::from_utf8_lossy(&straight.stderr)
    );
    let first = run("resumed", &["--stop-after", "1"]);
    assert!(
        first.status.success(),
        "{}",
        String::from_utf8_lossy(&first.stderr)
    );
    assert!(String::from_utf8_lossy(&first.stdout).contains("resume with --resume"));
    let refused = run("resumed", &[]);
    assert!(String::from_utf8_lossy(&refused.stderr).contains("pass --resume"));
    let rest = run("resumed", &["--resume"]);
    assert!(
        rest.status.success(),
        "{}",
        String::from_utf8_lossy(&rest.stderr)
    );
    let ckpt = d.join("straight/checkpoint.safetensors");
    let resumed = d.join("resumed/checkpoint.safetensors");
    assert!(d.join("straight/log.csv").is_file() && d.join("straight/loss_curve.png").is_file());
    // the weights after the resumed run equal the uninterrupted run's (the header differs
    // only in timings): compare the files' tensor bytes through the planner
    let plan = |ckpt: &Path, out: &str| perfect_tracking_plans(&scenario, ckpt, &d.join(out));
    assert_eq!(plan(&ckpt, "sim-a"), plan(&resumed, "sim-b"));

    let adapter = gapsim()
        .arg("train-adapter")
        .arg("--suite")
        .arg(&scenario)
        .arg("--planner")
        .arg(format!("plantf:{}", ckpt.display()))
        .args(["--steps", "512", "--num-envs", "4", "--ppo"])
        .arg(write(
            &d,
            "ppo.json",
            r#"{"num_steps": 64, "num_minibatches": 2, "update_epochs": 1, "hidden": [8]}"#,
        ))
        .arg("--out")
        .arg(d.join("adapter"))
        .output()
        .unwrap();
    assert!(
        adapter.status.success(),
        "{}",
        String::from_utf8_lossy(&adapter.stderr)
    );

    // the imitation-gap table with the frozen network beside log replay
    let csv = imitation_gap(
        &scenario,
        &[
            "--planners".into(),
            format!("log-replay,plantf:{}", ckpt.display()),
            "--replan-interval".into(),
            "2".into(),
            "--no-dynamic".into(),
        ],
        &d.join("gap"),
    );
    // 2 planners x (perfect, lqr, ilqr) x (log, idm agents)
    assert_eq!(csv.lines().count(), 1 + 12, "{csv}");
    assert_eq!(
        csv.lines()
            .filter(|l| l.starts_with("plantf:straight,"))
            .count(),
        6,
        "{csv}"
    );
    let md = std::fs::read_to_string(d.join("gap/imitation_gap.md")).unwrap();
    assert!(
        md.contains("## plantf:straight + tracker, kinematic bicycle")
            && md.contains("--planners log-replay,plantf:")
            && md.contains("--replan-interval 2"),
        "{md}"
    );

    // planTF's replan interval: a network follows its plan between replans; a rule-based
    // planner is told it plans every iteration (the network named by its training folder)
    let replan = gapsim()
        .args(["simulate", "--suite"])
        .arg(&scenario)
        .arg("--planner")
        .arg(format!("plantf:{}", d.join("straight").display()))
        .args(["--tracker", "lqr", "--replan-interval", "4"])
        .output()
        .unwrap();
    assert!(
        replan.status.success(),
        "{}",
        String::from_utf8_lossy(&replan.stderr)
    );
    let rule = gapsim()
        .args(["simulate", "--suite"])
        .arg(&scenario)
        .args(["--planner", "idm", "--replan-interval", "4"])
        .output()
        .unwrap();
    assert!(!rule.status.success());
    let err = String::from_utf8_lossy(&rule.stderr);
    assert!(
        err.contains("--replan-interval 4") && err.contains("rule-based"),
        "{err}"
    );

    let bad = gapsim()
        .args(["simulate", "--suite"])
        .arg(&scenario)
        .args(["--planner", "plantf:/nonexistent/plantf.safetensors"])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("/nonexistent/plantf.safetensors"), "{err}");
    // a folder without a checkpoint: named, and the I/O error said once
    let folder = gapsim()
        .args(["simulate", "--suite"])
        .arg(&scenario)
        .arg("--planner")
        .arg(format!("plantf:{}", d.join("gap").display()))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&folder.stderr);
    assert!(!folder.status.success() && err.contains("gap"), "{err}");
    assert_eq!(err.matches("Is a directory").count(), 1, "{err}");
}

/// `train-planner --stream`: every epoch trains on 14 fresh scenarios, the closed-loop
/// NR-CLS on validation scenarios is recorded each epoch, and the learning curves are drawn.
#[test]
fn a_streamed_training_records_its_learning_curve() {
    let d = scratch_dir("train-planner-stream");
    let config = write(
        &d,
        "plantf.json",
        r#"{"model": {"dim": 16, "encoder_depth": 1, "num_heads": 2, "num_modes": 2},
            "epochs": 2, "batch_size": 16, "sample_every": 40}"#,
    );
    let o = gapsim()
        .args(["train-planner", "--stream", "--per-type", "1"])
        .args([
            "--stream-val-per-type",
            "1",
            "--eval-every",
            "1",
            "--eval-per-type",
            "1",
        ])
        .arg("--config")
        .arg(&config)
        .args(["--torch-threads", "1", "--out"])
        .arg(d.join("run"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("a stream of 14 fresh scenarios per epoch"),
        "{out}"
    );
    let log = std::fs::read_to_string(d.join("run/log.csv")).unwrap();
    let rows: Vec<Vec<&str>> = log
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!(rows.len(), 2, "{log}");
    // 14 scenarios x 5 samples (172 training frames, one every 40) per epoch
    assert_eq!((rows[0][2], rows[1][2]), ("70", "140"), "{log}");
    for r in &rows {
        let nr_cls: f64 = r[17].parse().unwrap();
        assert!((0.0..=100.0).contains(&nr_cls), "{log}");
    }
    assert!(d.join("run/learning_curve_min_ade.png").is_file());
    assert!(d.join("run/learning_curve_nr_cls.png").is_file());
}

/// `train-planner --stream --dagger`: from the second epoch the network drives 14 fresh
/// scenarios and the expert's takeovers (3 per drive, at iterations 50, 100, 150) replace
/// as many of the epoch's 70 samples; without --stream, or from epoch 1, it is refused.
#[test]
fn dagger_replaces_samples_with_the_expert_s_takeovers() {
    let d = scratch_dir("train-planner-dagger");
    let config = write(
        &d,
        "plantf.json",
        r#"{"model": {"dim": 16, "encoder_depth": 1, "num_heads": 2, "num_modes": 2},
            "epochs": 3, "batch_size": 16, "sample_every": 40}"#,
    );
    let run = |extra: &[&str], out: &str| {
        gapsim()
            .args([
                "train-planner",
                "--per-type",
                "1",
                "--stream-val-per-type",
                "1",
            ])
            .args(extra)
            .arg("--config")
            .arg(&config)
            .args(["--torch-threads", "1", "--out"])
            .arg(d.join(out))
            .output()
            .unwrap()
    };
    let o = run(
        &[
            "--stream",
            "--dagger",
            "--dagger-from",
            "2",
            "--dagger-per-type",
            "1",
            "--dagger-every",
            "50",
        ],
        "run",
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = String::from_utf8_lossy(&o.stdout);
    assert_eq!(
        out.matches("DAgger drove 14 scenarios (0 failed)").count(),
        2,
        "{out}"
    );
    let log = std::fs::read_to_string(d.join("run/log.csv")).unwrap();
    let rows: Vec<Vec<&str>> = log
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    // the epochs keep their 70 samples; epochs 2 and 3 hold up to 14 x 3 takeovers
    assert_eq!(
        rows.iter().map(|r| r[2]).collect::<Vec<_>>(),
        ["70", "140", "210"],
        "{log}"
    );
    // every drive makes its 3 takeovers: a sample each, or left out as unclean (this
    // barely trained network crashes often); the log counts the samples
    let said: Vec<(usize, usize)> = out
        .lines()
        .filter_map(|l| {
            let (_, rest) = l.split_once(" s: ")?;
            let mut words = rest.split([' ', '(']).filter(|w| !w.is_empty());
            let samples = words.next()?.parse().ok()?;
            let unclean = words.nth(2)?.parse().ok()?;
            Some((samples, unclean))
        })
        .collect();
    assert_eq!(said.len(), 2, "{out}");
    assert!(said.iter().all(|(n, u)| n + u == 42), "{out}");
    let takeovers: Vec<usize> = rows.iter().map(|r| r[12].parse().unwrap()).collect();
    assert_eq!(takeovers, [0, said[0].0, said[1].0], "{log}");
    // stopped after epoch 2 and resumed: the same run (the drives of epoch 3 are the
    // checkpoint's), all but the timing columns
    let dagger = [
        "--stream",
        "--dagger",
        "--dagger-from",
        "2",
        "--dagger-per-type",
        "1",
        "--dagger-every",
        "50",
    ];
    let first = run(&[&dagger[..], &["--stop-after", "2"]].concat(), "resumed");
    assert!(first.status.success());
    let again = run(&[&dagger[..], &["--resume"]].concat(), "resumed");
    assert!(
        again.status.success(),
        "{}",
        String::from_utf8_lossy(&again.stderr)
    );
    let untimed = |log: &str| -> Vec<String> {
        log.lines()
            .map(|l| {
                let mut c: Vec<&str> = l.split(',').collect();
                c.drain(10..12); // samples_per_s, build_s
                c.join(",")
            })
            .collect()
    };
    let resumed = std::fs::read_to_string(d.join("resumed/log.csv")).unwrap();
    assert_eq!(untimed(&resumed), untimed(&log));
    for (args, want) in [
        (&["--dagger"][..], "--dagger needs --stream"),
        (
            &["--stream", "--dagger", "--dagger-from", "1"][..],
            "--dagger-from 1: expected 2 to 3",
        ),
    ] {
        let o = run(args, "refused");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(want), "{err}");
    }
}

fn metric_cases() -> PathBuf {
    std::env::var_os("GAPSIM_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared"))
        .join("metric_conformance")
}

#[test]
fn score_matches_nuplan_on_the_shared_cases_and_fails_on_a_mismatch() {
    let shared = metric_cases();
    assert!(shared.is_dir(), "{} not found", shared.display());
    let all = gapsim().arg("score").arg(&shared).output().unwrap();
    let stdout = String::from_utf8_lossy(&all.stdout);
    assert!(
        all.status.success() && stdout.contains("20 of 20"),
        "{stdout}"
    );
    // One case with nuPlan's score moved by 0.01, in a scratch folder (scenario by absolute path).
    let d = scratch_dir("score");
    let read = |name: &str| -> Value {
        serde_json::from_str(&std::fs::read_to_string(shared.join(name)).unwrap()).unwrap()
    };
    let mut case = read("womd_4__expert.json");
    case["scenario"] = Value::from(shared.join("scenarios/womd_4.json").to_str().unwrap());
    let mut expected = read("womd_4__expert.nuplan.expected.json");
    expected["score"] = Value::from(expected["score"].as_f64().unwrap() + 0.01);
    let case_path = write(&d, "womd_4__expert.json", &case.to_string());
    write(
        &d,
        "womd_4__expert.nuplan.expected.json",
        &expected.to_string(),
    );
    let bad = gapsim().arg("score").arg(&d).output().unwrap();
    let stdout = String::from_utf8_lossy(&bad.stdout);
    assert!(
        !bad.status.success() && stdout.contains("MISMATCH") && stdout.contains("0 of 1"),
        "{stdout}"
    );
    let out = d.join("result.json");
    let one = gapsim()
        .arg("score")
        .arg(&case_path)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(!one.status.success());
    let result: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(result["format"], "gapsim-metric-result/1");
    assert_eq!(result["inputs"]["expert_states"], 81);
    assert!(
        result["metrics"]["ego_progress_along_expert_route"]["score"]
            .as_f64()
            .unwrap()
            < 1.0
    );
}

/// A sharded simulate run, merged, writes the bytes one run writes (scenarios.csv and
/// summary.json), for log and IDM agents; the merge refuses a missing shard, a shard given
/// twice and a shard of another run.
#[test]
fn sharded_simulate_merges_to_the_single_run_byte_for_byte() {
    let d = scratch_dir("shards");
    let gen = gapsim()
        .args([
            "generate",
            "--suite",
            "synth-train",
            "--per-type",
            "1",
            "--out",
        ])
        .arg(&d)
        .output()
        .unwrap();
    assert!(
        gen.status.success(),
        "{}",
        String::from_utf8_lossy(&gen.stderr)
    );
    let suite = d.join("synth-train-seed0-n1.bin");
    assert!(suite.is_file());
    let simulate = |agents: &str, shard: Option<&str>, out: &Path| {
        let mut c = gapsim();
        c.arg("simulate")
            .arg("--suite")
            .arg(&suite)
            .args(["--tracker", "lqr", "--agents", agents, "--out"])
            .arg(out);
        if let Some(s) = shard {
            c.args(["--shard", s]);
        }
        let o = c.output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    let merge = |shards: &[PathBuf], out: &Path| {
        gapsim()
            .arg("merge-shards")
            .args(shards)
            .arg("--out")
            .arg(out)
            .output()
            .unwrap()
    };
    for agents in ["log", "idm"] {
        let whole = d.join(format!("whole-{agents}"));
        simulate(agents, None, &whole);
        let shards: Vec<PathBuf> = (0..3)
            .map(|i| {
                let dir = d.join(format!("shard-{agents}-{i}"));
                simulate(agents, Some(&format!("{i}/3")), &dir);
                dir
            })
            .collect();
        let merged = d.join(format!("merged-{agents}"));
        // any order
        let o = merge(
            &[shards[2].clone(), shards[0].clone(), shards[1].clone()],
            &merged,
        );
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        for file in ["scenarios.csv", "summary.json"] {
            let a = std::fs::read(whole.join(file)).unwrap();
            let b = std::fs::read(merged.join(file)).unwrap();
            assert!(a == b, "{agents}: {file} differs from the single run's");
        }
        let csv = std::fs::read_to_string(merged.join("scenarios.csv")).unwrap();
        assert_eq!(csv.lines().count(), 15, "14 scenarios and the header");
        // a missing shard, a shard twice
        let o = merge(&shards[..2], &d.join("bad"));
        assert!(!o.status.success());
        assert!(String::from_utf8_lossy(&o.stderr).contains("every shard exactly once"));
        let twice = [shards[0].clone(), shards[0].clone(), shards[1].clone()];
        assert!(!merge(&twice, &d.join("bad")).status.success());
    }
    // shards of two runs (log and IDM agents) do not merge
    let o = merge(
        &[
            d.join("shard-log-0"),
            d.join("shard-idm-1"),
            d.join("shard-log-2"),
        ],
        &d.join("bad"),
    );
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("is a shard of another run"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    // a bad spec and a shard without --out are refused
    for (args, message) in [
        (&["--shard", "3/3", "--out", "x"][..], "expected I/N"),
        (&["--shard", "0/3"][..], "--shard needs --out"),
        (
            &["--shard", "0/15", "--out", "x"][..],
            "has only 14 scenarios",
        ),
    ] {
        let o = gapsim()
            .arg("simulate")
            .arg("--suite")
            .arg(&suite)
            .args(args)
            .output()
            .unwrap();
        assert!(!o.status.success());
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(e.contains(message), "{args:?}: {e}");
    }
}

/// A suite generated in parts and merged is the file one `gapsim generate` writes, byte for
/// byte, whatever the number of parts; a missing part is refused.
#[test]
fn suite_parts_merge_to_the_generated_suite_byte_for_byte() {
    let d = scratch_dir("suite-parts");
    let generate = |extra: &[&str]| {
        let o = gapsim()
            .args([
                "generate",
                "--suite",
                "synth-train",
                "--per-type",
                "1",
                "--out",
            ])
            .arg(&d)
            .args(extra)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    generate(&[]);
    let whole = std::fs::read(d.join("synth-train-seed0-n1.bin")).unwrap();
    for n in [1usize, 2, 3] {
        let parts: Vec<PathBuf> = (0..n)
            .map(|i| {
                generate(&["--shard", &format!("{i}/{n}")]);
                d.join(format!("synth-train-seed0-n1.shard-{i}-of-{n}.bin"))
            })
            .collect();
        let merged = d.join(format!("merged-{n}.bin"));
        let o = gapsim()
            .arg("merge-suites")
            .args(parts.iter().rev())
            .arg("--out")
            .arg(&merged)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        assert!(std::fs::read(&merged).unwrap() == whole, "{n} parts");
        if n == 3 {
            let o = gapsim()
                .arg("merge-suites")
                .args(&parts[..2])
                .arg("--out")
                .arg(d.join("bad.bin"))
                .output()
                .unwrap();
            assert!(!o.status.success());
            assert!(String::from_utf8_lossy(&o.stderr).contains("exactly once"));
        }
    }
    // the hard suite is selected from the whole of synth-val14: it has no parts
    let o = gapsim()
        .args([
            "generate",
            "--suite",
            "synth-test14-hard",
            "--shard",
            "0/2",
            "--out",
        ])
        .arg(&d)
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("generate synth-val14 in parts"));
}

/// The two processes of a distributed adapter run, driven by hand as
/// `gapsim.distributed.train_adapter` drives them: `train-adapter --external-rollouts`
/// requests a part, `adapter-worker` answers a bad line with an error line and a good one
/// with the part, the learner updates from it; a closed stdin stops the learner with a
/// checkpoint that `--resume` continues. The update equals the one a single-process
/// `train-adapter` makes. Bad worker arguments are named.
#[test]
fn train_adapter_with_external_rollouts_and_an_adapter_worker() {
    use std::io::{BufRead, BufReader, Write};
    let d = scratch_dir("external-rollouts");
    let scenario = womd_scenario(&d);
    // stdin closed at once: the learner asks for update 0's parts and stops
    let first = train(&d, &scenario, "ext", &["--external-rollouts"]);
    let stderr = String::from_utf8_lossy(&first.stderr);
    assert!(first.status.success(), "{stderr}");
    assert!(stderr.contains("stdin closed at update 0"), "{stderr}");
    let request: Value = serde_json::from_slice(&first.stdout).unwrap();
    assert_eq!(request["update"], 0);
    let weights = request["weights"].as_str().unwrap().to_owned();
    assert!(d.join("ext/checkpoint.safetensors").is_file());

    let mut worker = gapsim()
        .arg("adapter-worker")
        .arg("--run")
        .arg(d.join("ext/run.json"))
        .args(["--worker", "0", "--num-envs", "4"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let part = d.join("part-0.bin");
    let mut stdin = worker.stdin.take().unwrap();
    writeln!(stdin, "hello").unwrap();
    writeln!(stdin, "{}", json!({"weights": weights, "out": part})).unwrap();
    drop(stdin);
    let replies: Vec<Value> = BufReader::new(worker.stdout.take().unwrap())
        .lines()
        .map(|l| serde_json::from_str(&l.unwrap()).unwrap())
        .collect();
    assert!(worker.wait().unwrap().success());
    assert_eq!(replies.len(), 2, "{replies:?}");
    let error = replies[0]["error"].as_str().unwrap();
    assert!(
        error.contains("worker 0") && error.contains("\"weights\""),
        "{error}"
    );
    assert_eq!(replies[1]["update"], 0);
    assert_eq!(replies[1]["env_steps"], 4 * 64);

    // the learner resumes, updates from the part, asks for update 1 and stops
    let mut learner = train_command(&d, &scenario, "ext", &["--external-rollouts", "--resume"]);
    learner
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let mut child = learner.spawn().unwrap();
    writeln!(
        child.stdin.take().unwrap(),
        "{}",
        json!({ "parts": [part] })
    )
    .unwrap();
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("stdin closed at update 1"), "{stderr}");
    let local = train(&d, &scenario, "local", &["--stop-after", "1"]);
    assert!(local.status.success());
    assert_eq!(
        log_without_timings(&d.join("ext/log.csv")),
        log_without_timings(&d.join("local/log.csv"))
    );

    for (args, expected) in [
        (
            vec!["--worker", "256", "--num-envs", "4"],
            "--worker 256: expected 0 to 255",
        ),
        (
            vec!["--worker", "0", "--num-envs", "0"],
            "worker 0: the envs",
        ),
    ] {
        let out = gapsim()
            .arg("adapter-worker")
            .arg("--run")
            .arg(d.join("ext/run.json"))
            .args(args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && err.contains(expected), "{err}");
    }
    let out = gapsim()
        .args([
            "adapter-worker",
            "--run",
            "missing.json",
            "--worker",
            "0",
            "--num-envs",
            "1",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--run: cannot read missing.json"), "{err}");
}
