//! The Python environment of a compose file's Python services (`[python]`): a virtual
//! environment created on first use and reinstalled when its package list or a package's
//! `pyproject.toml` changes.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, Result, bail};

use crate::compose::{Compose, PythonEnv};

/// The interpreter that creates the environment (`WPG_PYTHON` overrides it).
const BASE_PYTHON: &str = "python3";
/// File in the environment recording what was installed.
const STAMP: &str = "wpg-installed.txt";

/// What is installed: the package entries and their `pyproject.toml` files' text.
fn manifest(compose: &Compose, env: &PythonEnv) -> Result<String> {
    let mut m = String::new();
    for p in &env.packages {
        let dir = compose.resolve(Path::new(PythonEnv::split(p).0));
        let pyproject = dir.join("pyproject.toml");
        let text = std::fs::read_to_string(&pyproject)
            .with_context(|| format!("reading {}", pyproject.display()))?;
        m.push_str(&format!("== {p}\n{text}\n"));
    }
    Ok(m)
}

/// Run `cmd`; on failure, the error names `what`, the command and its output, and, where the
/// output shows a cause a fresh machine commonly has, what to do about it ([`hint`]).
fn run(what: &str, cmd: &mut Command) -> Result<()> {
    let out = cmd.output().with_context(|| format!("{what}: starting {cmd:?}"))?;
    if !out.status.success() {
        let output = format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        let hint = hint(&output).map(|h| format!("\n{h}")).unwrap_or_default();
        bail!("{what} failed ({}): {:?}\n{output}{hint}", out.status, cmd);
    }
    Ok(())
}

/// What to do about a failed `python -m venv` or `pip install`, from its output: the causes a
/// fresh machine commonly has (Debian's Python without its venv module, no C compiler for a
/// package built from source, no route to the package index).
fn hint(output: &str) -> Option<&'static str> {
    let has = |needles: &[&str]| needles.iter().any(|n| output.contains(n));
    if has(&["ensurepip is not available", "No module named venv"]) {
        Some(
            "This Python has no venv module: install it (Debian/Ubuntu: `apt-get install \
             python3-venv`), or name another interpreter with WPG_PYTHON.",
        )
    } else if has(&[
        "command 'gcc' failed",
        "command 'cc' failed",
        "gcc: not found",
        "cc: not found",
        "No such file or directory: 'gcc'",
        "No such file or directory: 'cc'",
        "Unable to find a compiler",
    ]) {
        Some(
            "A package was built from source and there is no C compiler: install one (Debian/\
             Ubuntu: `apt-get install build-essential`), then run the command again.",
        )
    } else if has(&[
        "Failed to establish a new connection",
        "Temporary failure in name resolution",
        "Network is unreachable",
        "No matching distribution found",
        "Could not find a version that satisfies",
        "ProxyError",
    ]) {
        Some(
            "pip could not reach the package index. On a machine that reaches it, collect the \
             wheels from this repository: `pip wheel -w wheels setuptools wheel \
             ./clients/python ./services/sim` (the compose file's [python] packages); copy `wheels/` here and run the \
             command again with `PIP_NO_INDEX=1 PIP_FIND_LINKS=$PWD/wheels` set (pip reads both \
             from the environment).",
        )
    } else if has(&["requires a different Python"]) {
        Some(
            "The packages need Python >= 3.11: name such an interpreter with WPG_PYTHON (e.g. \
             WPG_PYTHON=python3.11) and delete the environment made with the older one.",
        )
    } else {
        None
    }
}

/// The environment's interpreter, after creating or updating the environment if needed.
/// Concurrent launchers wait for each other (a lock file beside the environment).
pub fn ensure(compose: &Compose) -> Result<PathBuf> {
    let Some(env) = &compose.file.python else {
        bail!("{}: no [python] table for the Python services", compose.path.display());
    };
    let venv = compose.resolve(&env.venv);
    let python = venv.join("bin").join("python");
    let wanted = manifest(compose, env)?;
    let installed = || std::fs::read_to_string(venv.join(STAMP)).ok();
    if python.is_file() && installed().as_deref() == Some(wanted.as_str()) {
        return Ok(python);
    }
    if let Some(parent) = venv.parent() {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("creating {}", parent.display()))?;
    }
    let lock_path = venv.with_extension("lock");
    let lock =
        File::create(&lock_path).with_context(|| format!("creating {}", lock_path.display()))?;
    let _lock = nix::fcntl::Flock::lock(lock, nix::fcntl::FlockArg::LockExclusive)
        .map_err(|(_, e)| anyhow::anyhow!("locking {}: {e}", lock_path.display()))?;
    // Another launcher may have done it while we waited.
    if python.is_file() && installed().as_deref() == Some(wanted.as_str()) {
        return Ok(python);
    }
    let base = std::env::var("WPG_PYTHON").unwrap_or_else(|_| BASE_PYTHON.into());
    if !python.is_file() {
        eprintln!(
            "{:>9} │ creating {} with {base} (first run: installs {} from the package index)",
            "python",
            venv.display(),
            env.packages.join(", ")
        );
        run(
            &format!(
                "creating the Python environment {} (needs Python >= 3.11 with the venv module)",
                venv.display()
            ),
            Command::new(&base).arg("-m").arg("venv").arg(&venv),
        )?;
    } else {
        eprintln!("{:>9} │ updating {} (a package changed)", "python", venv.display());
    }
    let mut pip = Command::new(&python);
    pip.args(["-m", "pip", "install", "--disable-pip-version-check", "--quiet"]);
    for p in &env.packages {
        let (dir, extras) = PythonEnv::split(p);
        let dir = std::fs::canonicalize(compose.resolve(Path::new(dir)))
            .with_context(|| format!("package {p}"))?;
        pip.arg("-e").arg(format!("{}{extras}", dir.display()));
    }
    run("installing the Python packages (needs the package index)", &mut pip)?;
    std::fs::write(venv.join(STAMP), &wanted)
        .with_context(|| format!("writing {}", venv.join(STAMP).display()))?;
    eprintln!("{:>9} │ ready: {}", "python", python.display());
    Ok(python)
}

#[cfg(test)]
mod tests {
    use super::hint;

    /// The messages are the tools' own: Debian's Python 3.11 without python3-venv, pip 23
    /// without a route to the index, and setuptools without a compiler.
    #[test]
    fn a_failed_set_up_says_what_to_install() {
        let no_venv = "The virtual environment was not created successfully because ensurepip \
                       is not available.  On Debian/Ubuntu systems, you need to install the \
                       python3-venv package using the following command.";
        assert!(hint(no_venv).unwrap().contains("apt-get install python3-venv"));
        let offline = "WARNING: Retrying (Retry(total=4, connect=None, read=None, redirect=None, \
                       status=None)) after connection broken by 'NewConnectionError(...: Failed \
                       to establish a new connection: [Errno -3] Temporary failure in name \
                       resolution')': /simple/mujoco/\nERROR: Could not find a version that \
                       satisfies the requirement mujoco==4.0.0";
        assert!(hint(offline).unwrap().contains("PIP_NO_INDEX=1"));
        let no_cc = "error: command 'gcc' failed: No such file or directory";
        assert!(hint(no_cc).unwrap().contains("build-essential"));
        assert_eq!(hint("ERROR: pyproject.toml: invalid table"), None);
    }
}
