//! The offline subcommands into a pipe whose reader has already gone (`wpg sim … | head`):
//! they finish their work and exit successfully, without a panic or a backtrace.

use std::path::Path;
use std::process::Command;

/// Run `wpg args` with standard output a pipe whose read end is closed before it starts, so
/// its first write fails with `EPIPE`; returns its standard error after asserting a clean exit.
fn into_closed_pipe(args: &[&str]) -> String {
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let run = Command::new(env!("CARGO_BIN_EXE_wpg"))
        .args(args)
        .current_dir(&root)
        .env("RUST_BACKTRACE", "1")
        .stdout(writer)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr).into_owned();
    for bad in ["panicked", "Broken pipe", "stack backtrace", "error"] {
        assert!(!stderr.contains(bad), "wpg {args:?}: {bad:?} on stderr:\n{stderr}");
    }
    assert!(run.status.success(), "wpg {args:?}: {}\n{stderr}", run.status);
    stderr
}

#[test]
fn sim_into_a_closed_pipe_writes_its_files_and_exits_cleanly() {
    let out = Path::new(env!("CARGO_TARGET_TMPDIR")).join("closed-stdout-sim");
    let _ = std::fs::remove_dir_all(&out);
    let out_arg = out.to_str().unwrap();
    let scenario = "config/scenarios/straight32.toml";
    into_closed_pipe(&["sim", "--scenario", scenario, "--out", out_arg, "--no-plots"]);
    // The report comes after the run and its files: all of them are there.
    for file in ["trajectory.csv", "footsteps.csv"] {
        assert!(out.join(file).is_file(), "no {file} in {}", out.display());
    }
}

#[test]
fn robot_init_into_a_closed_pipe_exits_cleanly() {
    let stderr = into_closed_pipe(&["robot", "init", "models/humanoid28/humanoid28.urdf"]);
    // It stopped at the failed write: the line after the config was not reached.
    assert!(!stderr.contains("proposed in"), "{stderr}");
}
