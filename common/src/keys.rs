//! Every Zenoh key expression of the project, built in one place.
//!
//! Layout: `wpg/{robot}/{service}/{topic}`. The table of `docs/keys.md` lists each key with its
//! message type; `tests` checks that table against [`ALL_TOPICS`].

use std::fmt;

/// Root segment of every key.
pub const ROOT: &str = "wpg";

/// A running piece of the pipeline, the `{service}` segment of a key.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Service {
    Footstep,
    Sync,
    Lateral,
    Wbik,
    /// The external tick source (a simulator) or the launcher's clock.
    Clock,
    /// The simulated robot (or a real robot's driver): applies the joints, measures the state.
    Sim,
}

impl Service {
    /// The four gait services, in data-flow order.
    pub const PIPELINE: [Service; 4] =
        [Service::Footstep, Service::Sync, Service::Lateral, Service::Wbik];

    pub fn name(self) -> &'static str {
        match self {
            Service::Footstep => "footstep",
            Service::Sync => "sync",
            Service::Lateral => "lateral",
            Service::Wbik => "wbik",
            Service::Clock => "clock",
            Service::Sim => "sim",
        }
    }

    pub fn from_name(name: &str) -> Option<Service> {
        [
            Service::Footstep,
            Service::Sync,
            Service::Lateral,
            Service::Wbik,
            Service::Clock,
            Service::Sim,
        ]
        .into_iter()
        .find(|s| s.name() == name)
    }
}

impl fmt::Display for Service {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Why a robot name cannot be a key segment.
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("robot name {name:?} is not a valid key segment: use 1-64 characters from [A-Za-z0-9_-]")]
pub struct BadRobotName {
    pub name: String,
}

/// Check that `robot` can be used as the `{robot}` segment.
pub fn check_robot(robot: &str) -> Result<(), BadRobotName> {
    let ok = !robot.is_empty()
        && robot.len() <= 64
        && robot.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
    if ok { Ok(()) } else { Err(BadRobotName { name: robot.to_owned() }) }
}

/// One topic: the service that publishes it, its last segment and its message type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Topic {
    pub service: Service,
    pub name: &'static str,
    pub message: &'static str,
}

impl Topic {
    /// The key expression of this topic for `robot`.
    pub fn key(&self, robot: &str) -> String {
        format!("{ROOT}/{robot}/{}/{}", self.service, self.name)
    }
}

/// External ticks (simulator → footstep); `Tick`.
pub const CLOCK: Topic = Topic { service: Service::Clock, name: "tick", message: "Tick" };
/// Gait commands (teleop, scripts → footstep); `Command`.
pub const COMMAND: Topic = Topic { service: Service::Footstep, name: "cmd", message: "Command" };
/// Command acknowledgements (footstep → clients); `CommandAck`.
pub const ACK: Topic = Topic { service: Service::Footstep, name: "ack", message: "CommandAck" };
/// Sagittal state and ZMP plan (footstep → sync); `GaitState`.
pub const GAIT_STATE: Topic =
    Topic { service: Service::Footstep, name: "state", message: "GaitState" };
/// Preview window and sagittal reference (sync → lateral); `LateralInput`.
pub const PREVIEW: Topic =
    Topic { service: Service::Sync, name: "preview", message: "LateralInput" };
/// Full Cartesian reference (lateral → wbik, users); `CartesianRef`.
pub const REFERENCE: Topic =
    Topic { service: Service::Lateral, name: "reference", message: "CartesianRef" };
/// Joint positions and base pose (wbik → robot, simulator, users); `JointState`.
pub const JOINTS: Topic = Topic { service: Service::Wbik, name: "joints", message: "JointState" };
/// Joint names and tick period (wbik, queryable); `RobotInfo`.
pub const ROBOT_INFO: Topic = Topic { service: Service::Wbik, name: "info", message: "RobotInfo" };

/// Footstep generator state after each tick, to resume after a restart; `Snapshot`.
pub const SNAPSHOT: Topic =
    Topic { service: Service::Footstep, name: "snapshot", message: "Snapshot" };
/// Measured state of the robot after each tick's joints were applied (simulator or robot
/// driver → gait, users); `SimState`.
pub const SIM_STATE: Topic = Topic { service: Service::Sim, name: "state", message: "SimState" };

/// Every data topic (the per-service `status` topics and liveliness tokens come on top).
pub const ALL_TOPICS: [Topic; 10] =
    [CLOCK, COMMAND, ACK, GAIT_STATE, PREVIEW, REFERENCE, JOINTS, ROBOT_INFO, SNAPSHOT, SIM_STATE];

/// Health report of `service` (about 1 Hz); `ServiceStatus`.
pub fn status(robot: &str, service: Service) -> String {
    format!("{ROOT}/{robot}/{service}/status")
}

/// Every service's status key of `robot`.
pub fn status_all(robot: &str) -> String {
    format!("{ROOT}/{robot}/*/status")
}

/// Liveliness token announcing that `service` runs for `robot`.
pub fn alive(robot: &str, service: Service) -> String {
    format!("{ROOT}/{robot}/alive/{service}")
}

/// All liveliness tokens of `robot`.
pub fn alive_all(robot: &str) -> String {
    format!("{ROOT}/{robot}/alive/*")
}

/// Liveliness token of an operator holding `robot`'s walk (the deadman's lease), and the key
/// of its heartbeat, an empty put every 100 ms; `holder` is unique per holder (its session
/// id). Only the operator may declare or put it (`clients/wpg/src/acl.rs`).
pub fn lease(robot: &str, holder: &str) -> String {
    format!("{ROOT}/{robot}/lease/{holder}")
}

/// All walk leases of `robot`.
pub fn lease_all(robot: &str) -> String {
    format!("{ROOT}/{robot}/lease/*")
}

/// The service named by a liveliness key, if it is one of ours.
pub fn service_of_alive_key(key: &str) -> Option<Service> {
    let mut parts = key.split('/');
    match (parts.next(), parts.next(), parts.next(), parts.next(), parts.next()) {
        (Some(ROOT), Some(_), Some("alive"), Some(s), None) => Service::from_name(s),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_follow_the_layout() {
        assert_eq!(GAIT_STATE.key("coman"), "wpg/coman/footstep/state");
        assert_eq!(CLOCK.key("coman"), "wpg/coman/clock/tick");
        assert_eq!(alive("coman", Service::Wbik), "wpg/coman/alive/wbik");
        assert_eq!(service_of_alive_key("wpg/coman/alive/sync"), Some(Service::Sync));
        assert_eq!(service_of_alive_key("wpg/coman/alive/sync/x"), None);
        assert_eq!(status("r", Service::Lateral), "wpg/r/lateral/status");
    }

    #[test]
    fn robot_names_are_checked() {
        assert!(check_robot("humanoid28").is_ok());
        for bad in ["", "a/b", "a*", "$x", "a b", &"x".repeat(65)] {
            assert!(check_robot(bad).is_err(), "{bad:?}");
        }
    }
}
