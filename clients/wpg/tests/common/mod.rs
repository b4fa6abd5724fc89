//! Helpers shared by the `wpg` crate's integration tests.
#![allow(dead_code)] // each test binary uses its own part

use std::path::{Path, PathBuf};

use wpg::calibrate::calibrate;
use wpg_common::config::Stack;

/// The repository's root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The `[multibody]` section of the shipped `config/robots/{robot}.toml` is what `wpg robot
/// calibrate` identifies on it today, and it explains most of the fore-aft error it models.
pub fn assert_fresh_calibration(robot: &str) {
    let path = root().join(format!("config/robots/{robot}.toml"));
    let stack =
        Stack::load(&path, &root().join("config/gait.toml"), &root().join("config/lateral.toml"))
            .unwrap_or_else(|e| panic!("{e}"));
    let shipped = stack.robot.multibody.clone().expect("a [multibody] section");
    let fresh = calibrate(&stack).unwrap_or_else(|e| panic!("{robot}: {e:#}"));
    let rows = [
        (&shipped.zmp_error_x, &fresh.multibody.zmp_error_x),
        (&shipped.zmp_error_y, &fresh.multibody.zmp_error_y),
    ];
    for (a, b) in rows {
        for (x, y) in a.iter().zip(b.iter()) {
            // The config keeps 7 significant digits.
            assert!(
                (x - y).abs() <= 1e-6 * y.abs() + 1e-12,
                "{robot}: [multibody] is stale ({x:e} shipped, {y:e} identified): run \
                 `wpg robot calibrate --robot {}` and replace the section",
                path.display()
            );
        }
    }
    println!(
        "{robot}: {} samples, RMS error {:.1} / {:.1} mm → {:.1} / {:.1} mm",
        fresh.samples,
        1e3 * fresh.rms_error[0],
        1e3 * fresh.rms_error[1],
        1e3 * fresh.rms_residual[0],
        1e3 * fresh.rms_residual[1]
    );
    // The fore-aft error, the large one, is mostly explained.
    assert!(fresh.rms_residual[0] < 0.35 * fresh.rms_error[0], "{robot}: {fresh:?}");
}
