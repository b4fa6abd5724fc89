//! The router's access-control list, written from the compose file (Zenoh's
//! `access_control`, default deny). Every session authenticates ([`wpg_node::auth`]); then:
//!
//! - every user may subscribe to, query and receive anything under `wpg/**` (observers read
//!   everything, nobody writes by default);
//! - the process of the compose file that runs a service (user `svc-<process>`) may put only
//!   that service's own keys (`wpg/{robot}/{service}/…` of its topics and its status) and
//!   declare only that service's liveliness token; the footstep's process alone acknowledges
//!   commands, the wbik's alone answers the robot-info query;
//! - the operator alone puts commands, holds walk leases and puts their heartbeats (the
//!   deadman, on the leases' own keys);
//! - the clock key is written only by the configured external clock ([`TickSource`]): the
//!   simulator, or an operator's client (`wpg up --external-clock` driven from Python); the
//!   launcher's own scenario driver runs in the router's session, which the router does not
//!   filter. With the internal clock nobody may put ticks.
//!
//! A denied put still returns `Ok` to its publisher: the message is dropped at the router.
//!
//! Its QoS rules ([`congestion`]) keep blocking congestion control only toward the sessions
//! of the compose file's processes: toward anyone else the router drops what it cannot send,
//! so a subscriber that stops reading misses messages instead of holding the walk.

use serde_json::{Value, json};
use wpg_common::keys::{self, Service};
use wpg_node::auth;

use crate::compose::Compose;

/// Every user a launch of `compose` needs in the credentials file.
pub fn users(compose: &Compose) -> Vec<String> {
    let mut users = vec![auth::OPERATOR.to_owned(), auth::OBSERVER.to_owned()];
    users.extend(compose.processes.iter().map(|p| auth::service_user(&p.name)));
    users
}

/// Who may put the pipeline's ticks (`keys::CLOCK`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TickSource {
    /// The footstep's process ticks itself: nobody.
    Internal,
    /// The simulator (or a robot driver) of the compose file.
    Simulator,
    /// An operator's client.
    Operator,
}

/// The keys `service` publishes for `robot` (its topics but the operator's commands, and
/// its status report).
fn own_keys(robot: &str, service: Service, ticks: TickSource) -> Vec<String> {
    let mut k: Vec<String> = keys::ALL_TOPICS
        .iter()
        .filter(|t| t.service == service && **t != keys::COMMAND && **t != keys::ROBOT_INFO)
        .map(|t| t.key(robot))
        .collect();
    if service == Service::Footstep {
        // The process of the footstep stage runs the tick scheduler and reports as `clock`.
        k.push(keys::status(robot, Service::Clock));
    }
    if service == Service::Sim && ticks == TickSource::Simulator {
        k.push(keys::CLOCK.key(robot));
    }
    k.push(keys::status(robot, service));
    k
}

fn rule(id: &str, messages: &[&str], flow: &str, key_exprs: Vec<String>) -> Value {
    json!({
        "id": id,
        "permission": "allow",
        "flows": [flow],
        "messages": messages,
        "key_exprs": key_exprs,
    })
}

/// The router's `qos/network` rules for `compose`. Per-tick data are published with blocking
/// congestion control (`wpg_node::Pub`), and a router that blocks toward a session whose
/// queue is full stops forwarding to everyone, for up to its `wait_before_close` (5 s): one
/// observer that never reads would freeze the walk. So the router sends every put, delete and
/// reply with drop congestion control, but keeps blocking toward the services' sessions
/// (their ids: [`auth::session_id`]), whose messages the pipeline needs.
pub fn congestion(compose: &Compose) -> anyhow::Result<Value> {
    let mut services = Vec::new();
    for p in &compose.processes {
        let user = auth::service_user(&p.name);
        let id = auth::session_id(&user, &auth::password(&user)?);
        services.extend(id);
    }
    let overwrite = |id: &str, zids: Option<&[String]>, cc: &str| {
        let mut egress = json!({
            "id": format!("{id}-egress"),
            "messages": ["put", "delete"],
            "flows": ["egress"],
            "overwrite": { "congestion_control": cc },
        });
        // A reply takes its query's congestion control: set on the query as it comes in.
        let mut queries = json!({
            "id": format!("{id}-queries"),
            "messages": ["query"],
            "flows": ["ingress"],
            "overwrite": { "congestion_control": cc },
        });
        if let Some(z) = zids {
            egress["zids"] = json!(z);
            queries["zids"] = json!(z);
        }
        [egress, queries]
    };
    let mut rules = overwrite("everyone-drops", None, "drop").to_vec();
    if !services.is_empty() {
        rules.extend(overwrite("services-block", Some(&services), "block"));
    }
    Ok(Value::Array(rules))
}

/// The `access_control` section of the router's configuration for `robot`'s `compose`.
pub fn access_control(compose: &Compose, robot: &str, ticks: TickSource) -> Value {
    let all = format!("{}/**", keys::ROOT);
    let mut operator_puts = vec![keys::COMMAND.key(robot), keys::lease_all(robot)];
    if ticks == TickSource::Operator {
        operator_puts.push(keys::CLOCK.key(robot));
    }
    let mut rules = vec![
        rule(
            "read-ingress",
            &["declare_subscriber", "query", "declare_liveliness_subscriber", "liveliness_query"],
            "ingress",
            vec![all.clone()],
        ),
        rule(
            "read-egress",
            &["put", "delete", "reply", "declare_subscriber", "liveliness_token"],
            "egress",
            vec![all.clone()],
        ),
        rule("operator", &["put", "liveliness_token"], "ingress", operator_puts),
    ];
    let mut subjects = vec![
        json!({ "id": "everyone", "usernames": users(compose) }),
        json!({ "id": auth::OPERATOR, "usernames": [auth::OPERATOR] }),
    ];
    let mut policies = vec![
        json!({ "rules": ["read-ingress", "read-egress"], "subjects": ["everyone"] }),
        json!({ "rules": ["operator"], "subjects": [auth::OPERATOR] }),
    ];
    for process in &compose.processes {
        let services: Vec<Service> =
            process.services.iter().filter_map(|s| Service::from_name(s)).collect();
        if services.is_empty() {
            continue;
        }
        let user = auth::service_user(&process.name);
        let puts: Vec<String> = services.iter().flat_map(|&s| own_keys(robot, s, ticks)).collect();
        let tokens: Vec<String> = services.iter().map(|&s| keys::alive(robot, s)).collect();
        let mut ids = vec![format!("{user}-put"), format!("{user}-alive")];
        rules.push(rule(&ids[0], &["put"], "ingress", puts));
        rules.push(rule(&ids[1], &["liveliness_token"], "ingress", tokens));
        if services.contains(&Service::Wbik) {
            let info = vec![keys::ROBOT_INFO.key(robot)];
            ids.push(format!("{user}-info"));
            rules.push(rule(&ids[2], &["declare_queryable", "reply"], "ingress", info.clone()));
            ids.push(format!("{user}-info-query"));
            rules.push(rule(&ids[3], &["query"], "egress", info));
        }
        subjects.push(json!({ "id": user, "usernames": [user] }));
        policies.push(json!({ "rules": ids, "subjects": [user] }));
    }
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    })
}
