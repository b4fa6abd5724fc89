//! The `wpg` command line's library: the offline pipeline ([`offline`]), scenario runs
//! ([`sim`]) and their files ([`record`], [`plots`]), their feasibility ([`feasibility`]), the command script player
//! ([`script`]), the robot body over the whole-body IK ([`robot`]), new robot configs
//! ([`robot_init`]) and their check ([`robot_check`]), the launcher
//! ([`compose`], [`launcher`]) and its networked walks ([`walk`]), teleop ([`teleop`]),
//! introspection ([`introspect`]), the 3D scene's recordings and live view ([`viz`]) and
//! picture ([`scene_png`]), and standard output that a closed pipe ends quietly ([`stdout`]).

pub mod acl;
pub mod calibrate;
pub mod compose;
pub mod feasibility;
pub mod introspect;
pub mod launcher;
pub mod offline;
pub mod plots;
pub mod python_env;
pub mod record;
pub mod robot;
pub mod robot_check;
pub mod robot_init;
pub mod scene_png;
pub mod script;
pub mod sim;
pub mod stdout;
pub mod teleop;
pub mod viz;
pub mod walk;
