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

fn run(what: &str, cmd: &mut Command) -> Result<()> {
    let out = cmd.output().with_context(|| format!("{what}: starting {cmd:?}"))?;
    if !out.status.success() {
        bail!(
            "{what} failed ({}): {:?}\n{}{}",
            out.status,
            cmd,
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
    }
    Ok(())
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
            "creating the Python environment (needs Python >= 3.11 with the venv module)",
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
