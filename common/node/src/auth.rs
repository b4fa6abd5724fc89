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
/// `None` for anyone else (a random id, Zenoh's default): 32 lowercase hex digits, the first
/// 16 bytes of SHA3-256 over a fixed label, the user and its password. Every host holding the
/// credentials file computes the same ids, and nobody without the password can predict them.
/// The router keeps blocking congestion control toward these ids only (`wpg up`'s QoS
/// rules), so a session that stops reading loses its own messages but never holds the walk.
pub fn session_id(user: &str, password: &str) -> Option<String> {
    use sha3::Digest;
    if !user.starts_with(SERVICE_PREFIX) {
        return None;
    }
    let digest = sha3::Sha3_256::digest(format!("hybrid-wpg session id\0{user}\0{password}"));
    Some(digest[..16].iter().map(|b| format!("{b:02x}")).collect())
}

/// The credentials directory.
pub fn secrets_dir() -> Result<PathBuf> {
    if let Some(d) = std::env::var_os(SECRETS_ENV).filter(|d| !d.is_empty()) {
        return Ok(PathBuf::from(d));
    }
    if let Some(d) = std::env::var_os("XDG_CONFIG_HOME").filter(|d| !d.is_empty()) {
        return Ok(PathBuf::from(d).join("hybrid-wpg"));
    }
    let home = std::env::var_os("HOME")
        .filter(|d| !d.is_empty())
        .ok_or_else(|| anyhow!("neither {SECRETS_ENV}, XDG_CONFIG_HOME nor HOME is set"))?;
    Ok(PathBuf::from(home).join(".config").join("hybrid-wpg"))
}

/// The dictionary file.
pub fn users_file() -> Result<PathBuf> {
    Ok(secrets_dir()?.join(USERS_FILE))
}

/// Create `dir` (0700) if needed and hold its lock file `lock` (concurrent launchers wait).
fn private_dir_locked(dir: &Path, lock: &str) -> Result<nix::fcntl::Flock<File>> {
    fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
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
}
