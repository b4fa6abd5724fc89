//! The first run on a machine: `wpg up` as a newcomer meets it, with credentials drawn anew,
//! kept from an older version, or impossible to write, and a router port already taken.
//! Each test has its own credentials directory (never the user's) and router port.

use std::os::unix::fs::PermissionsExt;
use std::path::Path;
use std::time::Duration;

use wpg_node::auth;
use wpg_tests::{Proc, bin, free_endpoint, root, scratch};

const COMPOSE: &str = "deploy/compose.toml";
/// The shortest shipped walk: 10 steps of 0.4 s.
const SCENARIO: &str = "config/scenarios/hardware_steer10.toml";

/// A password for service user `user` whose id an older version refused: it took the digest's
/// 32 hex digits as they are, and Zenoh refuses an id beginning with 0. Today's id drops the
/// leading zeros, so it is shorter exactly for those secrets.
fn secret_zenoh_refused(user: &str) -> String {
    (0u128..)
        .map(|i| format!("{i:032x}"))
        .find(|p| auth::session_id(user, p).is_some_and(|id| id.len() < 32))
        .expect("a secret")
}

/// A private credentials directory holding `text` as its users file.
fn credentials(dir: &Path, text: &str) {
    std::fs::create_dir_all(dir).unwrap();
    std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o700)).unwrap();
    let users = dir.join(auth::USERS_FILE);
    std::fs::write(&users, text).unwrap();
    std::fs::set_permissions(&users, std::fs::Permissions::from_mode(0o600)).unwrap();
}

#[test]
fn an_older_credentials_file_whose_ids_zenoh_refused_walks_unchanged() {
    // As an older version wrote it, for a machine that drew the bad secrets: every service's
    // old id began with 0, and `wpg up` failed at once ("Invalid id … Leading 0s").
    let dir = scratch("first-run-old-credentials").join("secrets");
    let compose = wpg::compose::Compose::load(&root().join(COMPOSE)).unwrap();
    let mut text =
        String::from("# hybrid-wpg users and passwords (user:password), made by `wpg up`\n");
    // An older file may also lack a user a newer version needs (here the observer).
    for user in wpg::acl::users(&compose).into_iter().filter(|u| u != auth::OBSERVER) {
        let secret = if user.starts_with(auth::SERVICE_PREFIX) {
            secret_zenoh_refused(&user)
        } else {
            format!("{:032x}", user.len())
        };
        text.push_str(&format!("{user}:{secret}\n"));
    }
    credentials(&dir, &text);
    let mut up = Proc::spawn_env(
        &bin("wpg"),
        &["up", "--walk", SCENARIO, "--router", &free_endpoint()],
        &[(auth::SECRETS_ENV, Some(&dir))],
    );
    let status = up.wait(Duration::from_secs(180));
    let log = up.output();
    assert!(status.success(), "{log}");
    assert!(log.contains("10 steps landed, 0 references and 0 joint messages lost"), "{log}");
    // Nothing for the user to delete or edit: every line is kept, the missing user added.
    let after = std::fs::read_to_string(dir.join(auth::USERS_FILE)).unwrap();
    let added = after.strip_prefix(&text).unwrap_or_else(|| panic!("rewritten:\n{after}"));
    assert!(added.starts_with("observer:") && added.lines().count() == 1, "{after}");
}

#[test]
fn a_second_wpg_up_on_the_same_port_says_it_is_taken_and_what_to_do() {
    let dir = scratch("first-run-port-taken").join("secrets");
    let endpoint = free_endpoint();
    let env = [(auth::SECRETS_ENV, Some(dir.as_path()))];
    let first = Proc::spawn_env(&bin("wpg"), &["up", "--router", &endpoint], &env);
    first.wait_for("router │ listening on", Duration::from_secs(90));
    let mut second =
        Proc::spawn_env(&bin("wpg"), &["up", "--walk", SCENARIO, "--router", &endpoint], &env);
    let status = second.wait(Duration::from_secs(60));
    let log = second.output();
    assert!(!status.success(), "{log}");
    assert!(log.contains(&format!("the router's endpoint {endpoint} is in use")), "{log}");
    assert!(log.contains("--router tcp/127.0.0.1:"), "{log}");
    // The first pipeline is untouched by the attempt.
    assert!(!first.output().contains("stopped"), "{}", first.output());
}

#[test]
fn a_home_where_nothing_can_be_written_is_named_with_the_way_out() {
    // HOME is a regular file: ~/.config cannot be made under it (a read-only or missing home
    // directory fails the same way, as do the services' and clients' look-ups).
    let dir = scratch("first-run-no-home");
    let home = dir.join("home-is-a-file");
    std::fs::write(&home, "").unwrap();
    let mut up = Proc::spawn_env(
        &bin("wpg"),
        &["up", "--walk", SCENARIO, "--router", &free_endpoint()],
        &[(auth::SECRETS_ENV, None), ("XDG_CONFIG_HOME", None), ("HOME", Some(&home))],
    );
    let status = up.wait(Duration::from_secs(60));
    let log = up.output();
    assert!(!status.success(), "{log}");
    let expected = format!(
        "creating the credentials directory {}: set {}",
        home.join(".config").join("hybrid-wpg").display(),
        auth::SECRETS_ENV
    );
    assert!(log.contains(&expected), "{log}");
}
