//! `cargo xtask eval-drawing | eval-pivoting | merge` on tiny runs: the JSON shapes, shards
//! merged equal to the unsharded run, thread counts that do not change results, clear errors
//! for bad flags; and the pipeline end to end (collect, train, one episode of each task).

use serde_json::Value;
use std::path::Path;
use std::process::{Command, Output};

fn xtask(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_xtask"))
        .args(args)
        .env("RUST_BACKTRACE", "0")
        .output()
        .unwrap()
}

fn ok(out: &Output) {
    assert!(
        out.status.success(),
        "xtask failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn read(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// The value with every `wall_s` (timing) removed.
fn untimed(mut v: Value) -> Value {
    fn strip(v: &mut Value) {
        match v {
            Value::Object(m) => {
                m.remove("wall_s");
                m.values_mut().for_each(strip);
            }
            Value::Array(a) => a.iter_mut().for_each(strip),
            _ => {}
        }
    }
    strip(&mut v);
    v
}

/// The baselines need no trained model: the fixed model (on drawing, it keeps the latent: a
/// models directory with a latent is needed, so these use pivoting's Jacobian) and the
/// pseudo-random policy.
const PIVOT_ARGS: [&str; 10] = [
    "--methods",
    "jacobian,pseudo-random",
    "--trials",
    "2",
    "--tools",
    "wrench",
    "--max-actions",
    "2",
    "--seed",
    "7",
];

fn eval_pivoting(out: &Path, extra: &[&str]) -> Output {
    let mut args = vec!["eval-pivoting", "--quiet", "--out", out.to_str().unwrap()];
    args.extend_from_slice(&PIVOT_ARGS);
    args.extend_from_slice(extra);
    xtask(&args)
}

fn check_split(s: &Value, n: usize) {
    let scores = s["scores"].as_array().unwrap();
    assert_eq!(scores.len(), n, "{s}");
    let mean = scores.iter().map(|v| v.as_f64().unwrap()).sum::<f64>() / n as f64;
    assert!((s["mean"].as_f64().unwrap() - mean).abs() < 1e-12);
    assert!(s["std"].as_f64().unwrap() >= 0.0);
    assert!(s["per_tool"].is_object());
}

#[test]
fn shards_merge_to_the_unsharded_run_whatever_the_threads() {
    let dir = tempfile::tempdir().unwrap();
    let full = dir.path().join("full");
    ok(&eval_pivoting(&full, &["--threads", "2"]));
    let v = read(&full.join("pivoting.json"));
    // The shape of Table 1's results.
    for m in ["jacobian", "pseudo-random"] {
        check_split(&v["methods"][m]["train"], 2);
        assert!(v["methods"][m]["train"]["per_tool"]["wrench"].is_object());
        assert!(v["methods"][m].get("test").is_none());
    }
    assert_eq!(v["trials_per_tool"], 2);
    assert_eq!(v["seed"], 7);
    assert!(v["wall_s"].as_f64().unwrap() > 0.0);
    let eps = v["episodes"].as_array().unwrap();
    assert_eq!(eps.len(), 4);
    // Every method meets the same trials.
    assert_eq!(eps[0]["seed"], eps[1]["seed"]);
    assert_ne!(eps[0]["seed"], eps[2]["seed"]);
    assert_eq!(
        eps[0]["pivoting"]["goal_deg"],
        eps[1]["pivoting"]["goal_deg"]
    );
    let table = std::fs::read_to_string(full.join("table.md")).unwrap();
    assert!(
        table.contains("## Pivoting") && table.contains("| Jacobian |"),
        "{table}"
    );
    assert!(table.contains("22.80 ± 36.70"), "{table}");
    // By the simulator's truth as well: the true final angle against the goal, computed here
    // from the episodes.
    assert!(table.contains("| Train, true (ours) |"), "{table}");
    let true_errors: Vec<f64> = eps
        .iter()
        .filter(|e| e["method"] == "jacobian")
        .map(|e| {
            let p = &e["pivoting"];
            let d = p["true_deg"].as_f64().unwrap() - p["goal_deg"].as_f64().unwrap();
            ((d + 180.0).rem_euclid(360.0) - 180.0).abs()
        })
        .collect();
    let n = true_errors.len() as f64;
    let mean = true_errors.iter().sum::<f64>() / n;
    let std = (true_errors.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt();
    let row = table
        .lines()
        .find(|l| l.starts_with("| Jacobian |"))
        .unwrap();
    let cells: Vec<&str> = row.split('|').map(str::trim).collect();
    assert_eq!(cells[3], format!("{mean:.2} ± {std:.2}"), "{row}");
    assert!(full.join("pivoting-strip.png").is_file());

    let sharded = dir.path().join("sharded");
    let shard_files: Vec<String> = (0..3)
        .map(|i| {
            ok(&eval_pivoting(
                &sharded,
                &["--shard", &format!("{i}/3"), "--threads", "1"],
            ));
            let f = sharded.join(format!("pivoting.shard-{i}-of-3.json"));
            assert!(f.is_file());
            f.to_str().unwrap().to_string()
        })
        .collect();
    // Incomplete: a clear error naming the missing shard.
    let merged = dir.path().join("merged");
    let out = xtask(&[
        "merge",
        merged.to_str().unwrap(),
        &shard_files[0],
        &shard_files[2],
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("1/3"), "{err}");
    let mut args = vec!["merge", merged.to_str().unwrap()];
    args.extend(shard_files.iter().map(String::as_str));
    ok(&xtask(&args));
    assert_eq!(
        untimed(read(&merged.join("pivoting.json"))),
        untimed(v),
        "merged shards differ from the unsharded run"
    );
    assert!(merged.join("table.md").is_file());
}

#[test]
fn bad_flags_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let cases: [(&[&str], &str); 6] = [
        (&["--methods", "ours"], "unknown method"),
        (&["--methods", "fixed"], "not a method of pivoting"),
        (&["--tools", "no_such_tool"], "no_such_tool"),
        (&["--tools", "hex_marker"], "this task needs"),
        (&["--shard", "3/2"], "--shard"),
        (&["--trials", "0"], "--trials"),
    ];
    for (flags, expect) in cases {
        let mut args = vec!["eval-pivoting", "--quiet", "--out", out];
        args.extend_from_slice(flags);
        let o = xtask(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{flags:?} succeeded");
        assert!(err.contains(expect), "{flags:?}: {err}");
        assert!(!err.contains("panicked"), "{flags:?}: {err}");
    }
    // A models directory without models: the error names the file.
    let o = xtask(&[
        "eval-drawing",
        "--quiet",
        "--out",
        out,
        "--models",
        out,
        "--methods",
        "bubble-dynamics",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("latent.safetensors"),
        "{err}"
    );
    // Merge refuses a mix of dataset and result files.
    let o = xtask(&["merge", out, "a.json", "b.mcap"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("mix"));
}

#[test]
fn collect_train_and_one_episode_of_each_task_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let d = |p: &str| dir.path().join(p).to_str().unwrap().to_string();
    for (task, tool) in [("drawing", "hex_marker"), ("pivoting", "wrench")] {
        ok(&xtask(&[
            "collect",
            "--task",
            task,
            "--tools",
            tool,
            "--samples",
            "12",
            "--block-samples",
            "6",
            "--quiet",
            "--out",
            &d(&format!("{task}.mcap")),
        ]));
    }
    // Trains on both files into `out`, with `extra` flags.
    let train = |out: &str, extra: &[&str]| {
        let (drawing, pivoting, out) = (d("drawing.mcap"), d("pivoting.mcap"), d(out));
        let mut args = vec![
            "train", "--quick", "--data", &drawing, &pivoting, "--out", &out,
        ];
        args.extend_from_slice(extra);
        ok(&xtask(&args));
    };
    // Every learned model of both tasks in `out` has `members` members on disk: the model and
    // its further members beside it (`NAME.i`), which the planner averages.
    let has_members = |out: &str, members: usize| {
        for task in ["drawing", "pivoting"] {
            for name in ["bubble-dynamics", "linear", "object-pose"] {
                for i in 0..members + 1 {
                    let file = match i {
                        0 => format!("{out}/{task}/{name}.safetensors"),
                        i => format!("{out}/{task}/{name}.{i}.safetensors"),
                    };
                    assert_eq!(
                        dir.path().join(&file).is_file(),
                        i < members,
                        "{file} with {members} members"
                    );
                }
            }
        }
    };
    train("models", &[]);
    has_members("models", membrane_dynamics::TrainConfig::default().ensemble);
    // An ensemble of two: the first member is the single model above, byte for byte.
    let config = d("ensemble.toml");
    std::fs::write(&config, "[dynamics]\nensemble = 2\n").unwrap();
    train("ensemble", &["--config", &config]);
    has_members("ensemble", 2);
    for file in [
        "pivoting/bubble-dynamics.safetensors",
        "drawing/linear.safetensors",
    ] {
        assert_eq!(
            std::fs::read(dir.path().join("models").join(file)).unwrap(),
            std::fs::read(dir.path().join("ensemble").join(file)).unwrap(),
            "{file}"
        );
    }
    let models = membrane_control::Models::load(
        &dir.path().join("ensemble"),
        membrane_control::TaskName::Pivoting,
        &[membrane_control::Method::BubbleDynamics],
    )
    .unwrap();
    assert_eq!(models.members(membrane_control::Method::BubbleDynamics), 2);
    ok(&xtask(&[
        "eval-pivoting",
        "--quiet",
        "--models",
        &d("ensemble"),
        "--methods",
        "bubble-dynamics",
        "--trials",
        "1",
        "--tools",
        "wrench",
        "--max-actions",
        "2",
        "--out",
        &d("eval-ensemble"),
    ]));
    for (task, tool) in [("drawing", "hex_marker"), ("pivoting", "wrench")] {
        ok(&xtask(&[
            &format!("eval-{task}"),
            "--quiet",
            "--models",
            &d("models"),
            "--methods",
            "bubble-dynamics,pseudo-random",
            "--trials",
            "1",
            "--tools",
            tool,
            "--max-actions",
            "2",
            "--out",
            &d("eval"),
        ]));
        let v = read(&dir.path().join("eval").join(format!("{task}.json")));
        for m in ["bubble-dynamics", "pseudo-random"] {
            check_split(&v["methods"][m]["train"], 1);
            if task == "drawing" {
                let p = &v["methods"][m]["train"]["precision"];
                assert_eq!(p["scores"].as_array().unwrap().len(), 1, "{p}");
            }
        }
        assert_eq!(v["trials_per_tool"], 1);
        let e = &v["episodes"][0];
        assert!(
            e["end"].is_string() && e["actions"].as_u64().unwrap() <= 2,
            "{e}"
        );
    }
    let table = std::fs::read_to_string(dir.path().join("eval").join("table.md")).unwrap();
    assert!(
        table.contains("## Drawing") && table.contains("## Pivoting"),
        "{table}"
    );
    assert!(table.contains("Bubble Dynamics (ours)"));
    assert!(dir.path().join("eval/drawing-strip.png").is_file());
    assert!(
        dir.path()
            .join("eval/drawing-overlay-bubble-dynamics.png")
            .is_file()
    );

    // Fine-tuning the shipped models on the same data starts where they are: after the first
    // epoch the latent and bubble dynamics fit the validation maps better than the models
    // trained from scratch above, and every model is written.
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/models");
    train("tuned", &["--init", shipped.to_str().unwrap()]);
    // The first epoch's value of `column` in a training CSV.
    let first = |file: &str, column: &str| -> f64 {
        let text = std::fs::read_to_string(dir.path().join(file)).unwrap();
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        let row: Vec<&str> = lines.next().unwrap().split(',').collect();
        let i = header.iter().position(|h| *h == column).unwrap();
        row[i].parse().unwrap()
    };
    for (file, column) in [
        ("latent.csv", "val_map_mse_m2"),
        ("pivoting/bubble-dynamics.csv", "val_map_mse_m2"),
        ("drawing/bubble-dynamics.csv", "val_map_mse_m2"),
    ] {
        let (scratch, tuned) = (
            first(&format!("models/{file}"), column),
            first(&format!("tuned/{file}"), column),
        );
        assert!(
            tuned < scratch,
            "{file}: fine-tuned {tuned} against {scratch} from scratch"
        );
    }
    for task in ["drawing", "pivoting"] {
        for m in ["bubble-dynamics", "linear", "object-pose"] {
            assert!(
                dir.path()
                    .join(format!("tuned/{task}/{m}.safetensors"))
                    .is_file()
            );
        }
    }
}
