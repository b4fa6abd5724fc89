//! Who a session is. Every session of the pipeline authenticates to the router with Zenoh's
//! user/password scheme (the `auth_usrpwd` feature, on in the workspace's zenoh); the router's
//! access-control list (written by `wpg up` from the compose file) then says what each user
//! may put and receive.
//!
//! The users and their passwords live in one dictionary file, `users.txt` (`user:password`
//! lines, the format the router reads), in a directory only the owner may read:
//! `$WPG_SECRETS_DIR`, else `$XDG_CONFIG_HOME/hybrid-wpg`, else `~/.config/hybrid-wpg`.
//! `wpg up` creates it on first use with a random 128-bit password per user; every `wpg`
//! command, service and the Python client on the same machine read their own line from it,
//! so nobody passes a password on a command line. For other hosts, copy the file (mode 0600).
//!
//! Links on `tls/` endpoints are TLS with mutual authentication: `wpg up` also makes a local
//! certificate authority and one certificate it signs (`tls/` in the same directory; its
//! names: localhost, the loopback addresses, this host's name and the compose file's router
//! hosts). The router accepts only peers with a certificate of that CA, and peers accept only
//! a router with one. For other hosts, copy the `tls/` directory with the users file.

use std::fs::{self, File, OpenOptions};
use std::io::Write;
use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow, bail};

/// Environment variable naming the credentials directory (overrides the default).
pub const SECRETS_ENV: &str = "WPG_SECRETS_DIR";
/// The dictionary file in the credentials directory.
pub const USERS_FILE: &str = "users.txt";

/// The operator: may put commands and hold the walk's lease (teleop, scenario drivers, the
/// Python client's default).
pub const OPERATOR: &str = "operator";
/// A read-only observer (`wpg status`, `wpg echo`, plots and recorders).
pub const OBSERVER: &str = "observer";

/// How the users the processes of a compose file run as begin.
pub const SERVICE_PREFIX: &str = "svc-";

/// The user a process of the compose file runs as (`svc-` and the process name).
pub fn service_user(process: &str) -> String {
    format!("{SERVICE_PREFIX}{process}")
}

/// The Zenoh session id of a service's session (`user` begins with [`SERVICE_PREFIX`]),
/// `None` for anyone else (a random id, Zenoh's default): the first 16 bytes of SHA3-256 over
/// a fixed label, the user and its password, read as one big-endian 128-bit number and written
/// as Zenoh writes ids, lowercase hex without leading zeros (Zenoh refuses an id that starts
/// with `0`, and the id 0). Every host holding the credentials file computes the same ids, and
/// nobody without the password can predict them.
///
/// Ids taken from older versions, the digest's 32 hex digits as they are, are the same string
/// whenever Zenoh accepted them; a secret whose digest began with `0` (about one in sixteen per
/// service user), which Zenoh refused, now gives the same digits without their leading zeros,
/// so an existing credentials file keeps working unchanged.
///
/// The router keeps blocking congestion control toward these ids only (`wpg up`'s QoS
/// rules), so a session that stops reading loses its own messages but never holds the walk.
pub fn session_id(user: &str, password: &str) -> Option<String> {
    use sha3::Digest;
    if !user.starts_with(SERVICE_PREFIX) {
        return None;
    }
    let digest = sha3::Sha3_256::digest(format!("hybrid-wpg session id\0{user}\0{password}"));
    let mut first = [0u8; 16];
    first.copy_from_slice(&digest[..16]);
    // `{:x}` writes no leading zeros; an all-zero digest prefix (2^-128) takes the id 1.
    Some(format!("{:x}", u128::from_be_bytes(first).max(1)))
}

/// The credentials directory: `$WPG_SECRETS_DIR`, else `$XDG_CONFIG_HOME/hybrid-wpg`, else
/// `~/.config/hybrid-wpg` with `~` from `$HOME` or, where `HOME` is unset (a service manager's
/// or a container's environment), from the user's entry in the password database.
pub fn secrets_dir() -> Result<PathBuf> {
    secrets_dir_from(|name| std::env::var_os(name), passwd_home)
}

/// This user's home directory in the password database.
fn passwd_home() -> Option<PathBuf> {
    let user = nix::unistd::User::from_uid(nix::unistd::getuid()).ok().flatten()?;
    Some(user.dir).filter(|d| !d.as_os_str().is_empty())
}

/// [`secrets_dir`] from the environment `var` and the password database's `home`.
fn secrets_dir_from(
    var: impl Fn(&str) -> Option<std::ffi::OsString>,
    home: impl FnOnce() -> Option<PathBuf>,
) -> Result<PathBuf> {
    let set = |name: &str| var(name).filter(|d| !d.is_empty()).map(PathBuf::from);
    if let Some(d) = set(SECRETS_ENV) {
        return Ok(d);
    }
    if let Some(d) = set("XDG_CONFIG_HOME") {
        return Ok(d.join("hybrid-wpg"));
    }
    let home = set("HOME").or_else(home).ok_or_else(|| {
        anyhow!(
            "neither {SECRETS_ENV}, XDG_CONFIG_HOME nor HOME is set, and this user has no home \
             directory in the password database: set {SECRETS_ENV} to a directory for the \
             credentials"
        )
    })?;
    Ok(home.join(".config").join("hybrid-wpg"))
}

/// The dictionary file.
pub fn users_file() -> Result<PathBuf> {
    Ok(secrets_dir()?.join(USERS_FILE))
}

/// Create `dir` (0700) if needed and hold its lock file `lock` (concurrent launchers wait).
fn private_dir_locked(dir: &Path, lock: &str) -> Result<nix::fcntl::Flock<File>> {
    fs::create_dir_all(dir).with_context(|| {
        format!(
            "creating the credentials directory {}: set {SECRETS_ENV} to a directory this user \
             may write (a read-only or missing home directory)",
            dir.display()
        )
    })?;
    fs::set_permissions(dir, fs::Permissions::from_mode(0o700))
        .with_context(|| format!("restricting {} to its owner", dir.display()))?;
    let lock_path = dir.join(lock);
    let file =
        File::create(&lock_path).with_context(|| format!("creating {}", lock_path.display()))?;
    nix::fcntl::Flock::lock(file, nix::fcntl::FlockArg::LockExclusive)
        .map_err(|(_, e)| anyhow!("locking {}: {e}", lock_path.display()))
}

/// Write `path` (0600) through a temporary file renamed over it.
fn write_private(path: &Path, text: &str) -> Result<()> {
    let tmp = path.with_extension("tmp");
    let mut f = OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .mode(0o600)
        .open(&tmp)
        .with_context(|| format!("creating {}", tmp.display()))?;
    f.write_all(text.as_bytes()).with_context(|| format!("writing {}", tmp.display()))?;
    f.sync_all().with_context(|| format!("writing {}", tmp.display()))?;
    fs::rename(&tmp, path).with_context(|| format!("replacing {}", path.display()))
}

/// `(user, password)` pairs of a dictionary file's text; blank lines and `#` comments skipped.
fn parse(text: &str) -> Vec<(&str, &str)> {
    text.lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .filter_map(|l| l.split_once(':'))
        .collect()
}

/// A new random password: 128 bits as 32 hex digits.
fn new_password() -> String {
    let bits: u128 = rand::random();
    format!("{bits:032x}")
}

/// Make sure the dictionary holds `users` (each with a password; existing ones are kept) and
/// return its path. Creates the directory (0700) and the file (0600) on first use; concurrent
/// launchers wait for each other on a lock file.
pub fn ensure_users<S: AsRef<str>>(users: &[S]) -> Result<PathBuf> {
    let dir = secrets_dir()?;
    let _lock = private_dir_locked(&dir, "users.lock")?;
    let path = dir.join(USERS_FILE);
    let text = match fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
        Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
    };
    let known: Vec<&str> = parse(&text).into_iter().map(|(u, _)| u).collect();
    let missing: Vec<&str> =
        users.iter().map(AsRef::as_ref).filter(|u| !known.contains(u)).collect();
    if missing.is_empty() {
        return Ok(path);
    }
    for u in &missing {
        if u.is_empty() || u.contains([':', '\n', '#']) {
            bail!("user name {u:?} cannot be written to {}", path.display());
        }
    }
    let mut out = if text.is_empty() {
        String::from("# hybrid-wpg users and passwords (user:password), made by `wpg up`\n")
    } else {
        text.clone()
    };
    if !out.ends_with('\n') {
        out.push('\n');
    }
    for u in missing {
        out.push_str(&format!("{u}:{}\n", new_password()));
    }
    write_private(&path, &out)?;
    Ok(path)
}

/// The password of `user`, from the dictionary file. Refuses a file that its group or others
/// may read (as ssh does with keys).
pub fn password(user: &str) -> Result<String> {
    let path = users_file()?;
    let meta = fs::metadata(&path).map_err(|e| {
        anyhow!(
            "no credentials at {} ({e}): `wpg up` creates them on first use on this machine; \
             on another host, copy that file there (mode 0600) or set {SECRETS_ENV}",
            path.display()
        )
    })?;
    if meta.permissions().mode() & 0o077 != 0 {
        bail!(
            "{} is readable by others (mode {:o}): `chmod 600` it",
            path.display(),
            meta.permissions().mode() & 0o777
        );
    }
    let text = fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    parse(&text).into_iter().find(|(u, _)| *u == user).map(|(_, p)| p.to_owned()).ok_or_else(|| {
        anyhow!("{} has no user {user:?} (`wpg up` adds the users it needs)", path.display())
    })
}

/// The TLS files in the credentials directory.
#[derive(Clone, Debug)]
pub struct TlsFiles {
    /// The local CA's certificate (PEM): what a peer's certificate must be signed by.
    pub ca: PathBuf,
    /// This machine's certificate (PEM), signed by the CA, and its private key.
    pub cert: PathBuf,
    pub key: PathBuf,
}

/// The TLS files' paths (they exist once [`ensure_tls`] ran).
pub fn tls_files() -> Result<TlsFiles> {
    let dir = secrets_dir()?.join("tls");
    Ok(TlsFiles { ca: dir.join("ca.pem"), cert: dir.join("node.pem"), key: dir.join("node.key") })
}

/// The CA's fixed parameters: with its stored key, they make the issuer again.
fn ca_params() -> Result<rcgen::CertificateParams> {
    let mut p = rcgen::CertificateParams::new(Vec::<String>::new())?;
    p.distinguished_name.push(rcgen::DnType::CommonName, "hybrid-wpg local CA");
    p.is_ca = rcgen::IsCa::Ca(rcgen::BasicConstraints::Unconstrained);
    p.key_usages = vec![rcgen::KeyUsagePurpose::KeyCertSign, rcgen::KeyUsagePurpose::CrlSign];
    p.not_after = rcgen::date_time_ymd(2100, 1, 1);
    Ok(p)
}

/// Make sure the CA and this machine's certificate exist, the certificate naming `names`
/// besides localhost, 127.0.0.1, ::1 and this host's name (a new certificate, signed by the
/// same CA, when a name is missing). Concurrent launchers wait for each other.
pub fn ensure_tls<S: AsRef<str>>(names: &[S]) -> Result<TlsFiles> {
    let files = tls_files()?;
    let dir = files.ca.parent().expect("tls directory").to_owned();
    let _lock = private_dir_locked(&dir, "tls.lock")?;
    let ca_key_path = dir.join("ca.key");
    let ca_key = match fs::read_to_string(&ca_key_path) {
        Ok(pem) => rcgen::KeyPair::from_pem(&pem)
            .with_context(|| format!("reading the CA key {}", ca_key_path.display()))?,
        Err(_) => {
            let key = rcgen::KeyPair::generate()?;
            let ca = ca_params()?.self_signed(&key)?;
            write_private(&ca_key_path, &key.serialize_pem())?;
            write_private(&files.ca, &ca.pem())?;
            key
        }
    };
    let mut wanted: Vec<String> = ["localhost", "127.0.0.1", "::1"].map(String::from).to_vec();
    if let Ok(host) = fs::read_to_string("/proc/sys/kernel/hostname") {
        wanted.extend(Some(host.trim().to_owned()).filter(|h| !h.is_empty()));
    }
    wanted.extend(names.iter().map(|n| n.as_ref().to_owned()));
    wanted.sort();
    wanted.dedup();
    let names_path = dir.join("node.names");
    let have = fs::read_to_string(&names_path).unwrap_or_default();
    let have: Vec<&str> = have.lines().collect();
    if files.cert.exists() && wanted.iter().all(|n| have.contains(&n.as_str())) {
        return Ok(files);
    }
    let issuer = rcgen::Issuer::new(ca_params()?, ca_key);
    let key = rcgen::KeyPair::generate()?;
    let mut params = rcgen::CertificateParams::new(wanted.clone())
        .context("a certificate name is neither a DNS name nor an IP address")?;
    params.distinguished_name.push(rcgen::DnType::CommonName, "hybrid-wpg node");
    params.extended_key_usages = vec![
        rcgen::ExtendedKeyUsagePurpose::ServerAuth,
        rcgen::ExtendedKeyUsagePurpose::ClientAuth,
    ];
    params.not_after = rcgen::date_time_ymd(2100, 1, 1);
    let cert = params.signed_by(&key, &issuer)?;
    write_private(&files.key, &key.serialize_pem())?;
    write_private(&files.cert, &cert.pem())?;
    write_private(&names_path, &wanted.join("\n"))?;
    Ok(files)
}

/// Whether an endpoint is a TLS link.
pub fn is_tls(endpoint: &str) -> bool {
    endpoint.starts_with("tls/")
}

/// Configure `config`'s TLS links with mutual authentication by the local CA: as a listener
/// (the router) or a connecting peer.
pub fn tls(config: &mut zenoh::Config, listener: bool) -> Result<()> {
    let f = tls_files()?;
    for p in [&f.ca, &f.cert, &f.key] {
        if !p.is_file() {
            bail!(
                "no TLS file {}: `wpg up` with a tls/ router endpoint creates them; on another \
                 host, copy the tls/ directory there",
                p.display()
            );
        }
    }
    let side = if listener { "listen" } else { "connect" };
    let tls = serde_json::json!({
        "root_ca_certificate": f.ca,
        format!("{side}_certificate"): f.cert,
        format!("{side}_private_key"): f.key,
        "enable_mtls": true,
    });
    config
        .insert_json5("transport/link/tls", &tls.to_string())
        .map_err(|e| anyhow!("zenoh config transport/link/tls: {e}"))
}

/// Authenticate `config`'s session as `user`; a service's session also takes its
/// [`session_id`].
pub fn authenticate(config: &mut zenoh::Config, user: &str) -> Result<()> {
    let password = password(user)?;
    if let Some(id) = session_id(user, &password) {
        config
            .insert_json5("id", &serde_json::to_string(&id)?)
            .map_err(|e| anyhow!("zenoh config id: {e}"))?;
    }
    let auth = serde_json::json!({ "user": user, "password": password });
    config
        .insert_json5("transport/auth/usrpwd", &auth.to_string())
        .map_err(|e| anyhow!("zenoh config transport/auth/usrpwd: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_dictionary_parses_user_password_lines_and_skips_comments() {
        let text = "# c\noperator:ab12\n\nsvc-pipeline:ff:00\nbroken\n";
        assert_eq!(parse(text), [("operator", "ab12"), ("svc-pipeline", "ff:00")]);
        assert_eq!(new_password().len(), 32);
        assert_ne!(new_password(), new_password());
    }

    #[test]
    fn the_credentials_directory_falls_back_to_the_password_database_without_home() {
        let env = |pairs: &'static [(&'static str, &'static str)]| {
            move |name: &str| pairs.iter().find(|(n, _)| *n == name).map(|(_, v)| v.into())
        };
        let passwd = || Some(PathBuf::from("/home/robot"));
        let dir = |pairs, home| secrets_dir_from(env(pairs), home).unwrap();
        assert_eq!(dir(&[(SECRETS_ENV, "/s"), ("HOME", "/h")], passwd), PathBuf::from("/s"));
        assert_eq!(dir(&[("XDG_CONFIG_HOME", "/x")], passwd), PathBuf::from("/x/hybrid-wpg"));
        assert_eq!(dir(&[("HOME", "/h")], passwd), PathBuf::from("/h/.config/hybrid-wpg"));
        // HOME unset or empty, as under a service manager: the password database's home.
        let from_passwd = PathBuf::from("/home/robot/.config/hybrid-wpg");
        assert_eq!(dir(&[], passwd), from_passwd);
        assert_eq!(dir(&[("HOME", ""), (SECRETS_ENV, "")], passwd), from_passwd);
        let e = secrets_dir_from(env(&[]), || None).unwrap_err().to_string();
        assert!(e.contains("set WPG_SECRETS_DIR"), "{e}");
        // This machine's user has an entry (the tests run as a user with a home).
        assert!(passwd_home().is_some_and(|h| h.is_absolute()));
    }

    /// `hashlib.sha3_256(b"hybrid-wpg session id\0svc-pipeline\0" + password).hexdigest()[:32]`
    /// by Python's standard library (an independent implementation of SHA3).
    const SVC_PIPELINE_ID: &str = "ca9c4e2adb9babb9b55d3469d6a44233";

    #[test]
    fn service_sessions_have_an_id_from_their_secret_and_nobody_else_has_one() {
        // The same value as the Python client's `auth.session_id` (hashlib's SHA3-256).
        let id = session_id("svc-pipeline", "00112233445566778899aabbccddeeff").unwrap();
        assert_eq!(id, SVC_PIPELINE_ID);
        assert!(id.parse::<zenoh::session::ZenohId>().is_ok(), "{id}");
        assert_ne!(session_id("svc-pipeline", "another password"), Some(id.clone()));
        assert_ne!(session_id("svc-sim", "00112233445566778899aabbccddeeff"), Some(id));
        assert_eq!(session_id(OPERATOR, "00112233445566778899aabbccddeeff"), None);
    }

    /// A secret whose digest begins with three zero digits, found with Python's hashlib:
    /// `hexdigest()[:32]` is `000f8eb0de44d5115d0f6f6ce106ea5e`, which Zenoh refuses ("Leading
    /// 0s are not valid"). The id keeps its digits and drops the zeros.
    #[test]
    fn a_digest_with_leading_zeros_gives_the_same_digits_without_them() {
        let id = session_id("svc-pipeline", "000000000000000000000000000006bc").unwrap();
        assert_eq!(id, "f8eb0de44d5115d0f6f6ce106ea5e");
        assert!("000f8eb0de44d5115d0f6f6ce106ea5e".parse::<zenoh::session::ZenohId>().is_err());
        assert!(id.parse::<zenoh::session::ZenohId>().is_ok());
    }

    /// Every secret gives an id that Zenoh's own parser takes, and that Zenoh writes back
    /// as the same string (the router's QoS rules and the robot-info replies compare ids as
    /// Zenoh prints them). 20 000 random secrets: about 1250 of them begin with a 0 digit.
    #[test]
    fn every_secret_gives_an_id_zenoh_accepts_and_prints_back_unchanged() {
        let mut leading_zero_digests = 0;
        for _ in 0..20_000 {
            let password = new_password();
            let id = session_id("svc-pipeline", &password).unwrap();
            let parsed: zenoh::session::ZenohId =
                id.parse().unwrap_or_else(|e| panic!("{password}: id {id} refused: {e}"));
            assert_eq!(parsed.to_string(), id, "{password}");
            assert!(id.len() <= 32 && !id.starts_with('0'), "{password}: {id}");
            use sha3::Digest;
            let digest =
                sha3::Sha3_256::digest(format!("hybrid-wpg session id\0svc-pipeline\0{password}"));
            leading_zero_digests += usize::from(digest[0] < 0x10);
        }
        // The case the old ids failed on was drawn: 1/16 of 20 000 is 1250 (3 sigma ≈ 100).
        assert!((1000..1500).contains(&leading_zero_digests), "{leading_zero_digests}");
    }
}
