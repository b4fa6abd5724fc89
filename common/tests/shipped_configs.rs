//! Every configuration file the repository ships loads and validates, and a malformed one
//! gets a message naming the file, the key and the problem.

use std::path::{Path, PathBuf};

use wpg_common::config::{GaitConfig, LateralConfig, RobotConfig, Scenario, load};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn files(dir: &str) -> Vec<PathBuf> {
    let mut v: Vec<_> = std::fs::read_dir(root().join(dir))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    v.sort();
    v
}

#[test]
fn every_shipped_file_loads() {
    let gait_path = root().join("config/gait.toml");
    let gait: GaitConfig = load(&gait_path).unwrap();
    let p = gait.params(&gait_path).unwrap();
    assert_eq!((p.step_ticks, p.dt), (40, 0.01));
    let lateral_path = root().join("config/lateral.toml");
    let lateral: LateralConfig = load(&lateral_path).unwrap();
    assert_eq!(lateral.params(&lateral_path, p.dt).unwrap().horizon, 200);
    let robots = files("config/robots");
    assert!(robots.len() >= 2);
    for r in robots {
        let c: RobotConfig = load(&r).unwrap_or_else(|e| panic!("{e}"));
        c.validate(&r).unwrap_or_else(|e| panic!("{e}"));
        // A URI (`package://…`) is resolved, with the model, by wpg-model's tests.
        if !c.urdf.to_string_lossy().contains("://") {
            assert!(r.parent().unwrap().join(&c.urdf).exists(), "{}: URDF", r.display());
        }
    }
    let scenarios = files("config/scenarios");
    assert!(scenarios.len() >= 4);
    for s in scenarios {
        let sc = Scenario::load(&s).unwrap_or_else(|e| panic!("{e}"));
        assert!(!sc.script.is_empty(), "{}", s.display());
    }
}

#[test]
fn malformed_scenarios_name_file_key_and_problem() {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("wpg-bad-scenario");
    std::fs::create_dir_all(&dir).unwrap();
    let good =
        std::fs::read_to_string(root().join("config/scenarios/hardware_steer10.toml")).unwrap();
    let abs =
        |rel: &str| root().join("config").join(rel).canonicalize().unwrap().display().to_string();
    let good = good
        .replace("\"../robots/humanoid28.toml\"", &format!("{:?}", abs("robots/humanoid28.toml")))
        .replace("\"../gait.toml\"", &format!("{:?}", abs("gait.toml")))
        .replace("\"../lateral.toml\"", &format!("{:?}", abs("lateral.toml")));
    let cases: [(&str, String, &str, &str); 4] = [
        (
            "typo",
            good.replace("[end]", "[end]\nidle_seconds = 2"),
            "end",
            "unknown field `idle_seconds`",
        ),
        ("type", good.replace("max_s = 30.0", "max_s = \"long\""), "end.max_s", "invalid type"),
        (
            "two",
            good.replace("steer_deg = 10.0", "steer_deg = 10.0\nstride_m = 0.3"),
            "script[1]",
            "exactly one",
        ),
        (
            "override",
            good.replace("[gait_overrides]", "[gait_overrides]\nstep = { duration_s = 0.405 }"),
            "step.duration_s",
            "whole number",
        ),
    ];
    for (name, text, key, problem) in cases {
        let path = dir.join(format!("{name}.toml"));
        std::fs::write(&path, text).unwrap();
        let err = Scenario::load(&path).unwrap_err();
        let msg = err.to_string();
        assert!(err.key.starts_with(key), "{name}: key {:?} in {msg}", err.key);
        assert!(msg.contains(problem), "{name}: {msg}");
        assert!(msg.contains(".toml"), "{name}: names a file: {msg}");
    }
    std::fs::remove_dir_all(&dir).ok();
}
