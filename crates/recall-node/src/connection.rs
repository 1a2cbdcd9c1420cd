//! The connection flags every role takes (`--mode`, `--connect`, `--listen`,
//! `--zenoh-config`, `--cfg KEY:JSON5`), and the Zenoh config they make.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Mode {
    Peer,
    Client,
    Router,
}

impl Mode {
    fn as_str(self) -> &'static str {
        match self {
            Mode::Peer => "peer",
            Mode::Client => "client",
            Mode::Router => "router",
        }
    }
}

/// How a process joins the Zenoh network.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct Connection {
    /// Zenoh mode (default: client of the router when `--connect` is given, peer
    /// otherwise; `recall router` is a router).
    #[arg(long, value_enum)]
    pub mode: Option<Mode>,
    /// Endpoint to connect to, e.g. `tcp/127.0.0.1:7447`; may be repeated.
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Endpoint to listen on, e.g. `tcp/0.0.0.0:7447`; may be repeated.
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// A Zenoh JSON5 config file to start from.
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
    /// Set one Zenoh config key, e.g. `--cfg 'scouting/multicast/enabled:false'`; may be repeated.
    #[arg(long = "cfg", value_name = "KEY:JSON5")]
    pub cfg: Vec<String>,
    /// Find peers by UDP multicast (Zenoh's default for peers); off unless asked for, so
    /// runs on one machine do not meet by accident.
    #[arg(long)]
    pub multicast_scouting: bool,
    /// A file holding `USER:PASSWORD` on one line: the user this process logs in to a
    /// secured router as (docs/security.md). Never on the command line, where `ps` shows it.
    #[arg(long, value_name = "FILE")]
    pub credentials: Option<PathBuf>,
    /// For `tls/` endpoints: the certificate authority (PEM) whose certificates this
    /// process trusts.
    #[arg(long, value_name = "FILE")]
    pub tls_ca: Option<PathBuf>,
    /// For `tls/` endpoints: this process's certificate (PEM), shown to whoever it meets;
    /// a router under `--mtls` reads the role from its common name.
    #[arg(long, value_name = "FILE", requires = "tls_key")]
    pub tls_cert: Option<PathBuf>,
    /// The private key (PEM) of `--tls-cert`.
    #[arg(long, value_name = "FILE", requires = "tls_cert")]
    pub tls_key: Option<PathBuf>,
}

impl Connection {
    /// The embedded all-in-one: a peer that neither scouts nor listens unless told to.
    pub fn embedded(listen: Vec<String>) -> Self {
        Self { mode: Some(Mode::Peer), listen, ..Self::default() }
    }

    /// The mode this process joins in: `--mode` if given; otherwise a process told where
    /// a router is joins as its client (a peer would also try to meet the other peers
    /// directly, which a router-centred deployment does not allow), and a process told
    /// nothing takes `default_mode`.
    pub fn mode(&self, default_mode: Mode) -> Mode {
        match self.mode {
            Some(mode) => mode,
            None if default_mode == Mode::Peer && !self.connect.is_empty() => Mode::Client,
            None => default_mode,
        }
    }

    pub fn zenoh_config(&self, default_mode: Mode) -> anyhow::Result<zenoh::Config> {
        let mut config = match &self.zenoh_config {
            Some(path) => zenoh::Config::from_file(path)
                .map_err(|e| anyhow::anyhow!("{e}"))
                .with_context(|| format!("reading the Zenoh config {}", path.display()))?,
            None => zenoh::Config::default(),
        };
        let insert = |config: &mut zenoh::Config, key: &str, value: String, flag: &str| {
            config
                .insert_json5(key, &value)
                .map_err(|e| anyhow::anyhow!("{flag}: Zenoh refused `{key}` = {value}: {e}"))
        };
        self.check_endpoints()?;
        let mode = self.mode(default_mode);
        insert(&mut config, "mode", format!("\"{}\"", mode.as_str()), "--mode")?;
        insert(&mut config, "connect/endpoints", serde_json::to_string(&self.connect)?, "--connect")?;
        if !self.listen.is_empty() || mode != Mode::Router {
            insert(&mut config, "listen/endpoints", serde_json::to_string(&self.listen)?, "--listen")?;
        }
        let multicast = self.multicast_scouting || (mode == Mode::Router && self.zenoh_config.is_none());
        insert(&mut config, "scouting/multicast/enabled", multicast.to_string(), "--multicast-scouting")?;
        if let Some(path) = &self.credentials {
            let (user, password) = read_credentials(path)?;
            insert(&mut config, "transport/auth/usrpwd/user", serde_json::to_string(&user)?, "--credentials")?;
            insert(&mut config, "transport/auth/usrpwd/password", serde_json::to_string(&password)?, "--credentials")?;
        }
        let path = |p: &PathBuf| serde_json::to_string(&p.display().to_string());
        if let Some(ca) = &self.tls_ca {
            insert(&mut config, "transport/link/tls/root_ca_certificate", path(ca)?, "--tls-ca")?;
        }
        if let (Some(cert), Some(key)) = (&self.tls_cert, &self.tls_key) {
            for side in ["listen", "connect"] {
                insert(&mut config, &format!("transport/link/tls/{side}_certificate"), path(cert)?, "--tls-cert")?;
                insert(&mut config, &format!("transport/link/tls/{side}_private_key"), path(key)?, "--tls-key")?;
            }
            // Zenoh shows a client's certificate only under its mutual-TLS switch; whether a
            // router asks for one is the router's `--mtls`.
            if mode != Mode::Router {
                insert(&mut config, "transport/link/tls/enable_mtls", "true".into(), "--tls-cert")?;
            }
        }
        for item in &self.cfg {
            let Some((key, value)) = item.split_once(':') else {
                bail!("--cfg `{item}` must look like KEY:JSON5, e.g. scouting/multicast/enabled:false");
            };
            insert(&mut config, key, value.to_string(), "--cfg")?;
        }
        Ok(config)
    }

    /// Checks every `--connect` and `--listen` endpoint before Zenoh does, whose own
    /// refusal is a debug dump with source paths.
    pub fn check_endpoints(&self) -> anyhow::Result<()> {
        for (flag, endpoints) in [("--connect", &self.connect), ("--listen", &self.listen)] {
            if let Some(bad) = endpoints.iter().find(|e| e.parse::<zenoh::config::EndPoint>().is_err()) {
                bail!(
                    "{flag} `{bad}` is not a Zenoh endpoint: it must look like PROTOCOL/ADDRESS, e.g. tcp/127.0.0.1:7447"
                );
            }
        }
        Ok(())
    }

    pub fn open(&self, default_mode: Mode) -> anyhow::Result<zenoh::Session> {
        use zenoh::Wait;
        let config = self.zenoh_config(default_mode)?;
        zenoh::open(config).wait().map_err(|e| anyhow::anyhow!("opening the Zenoh session: {e}"))
    }
}

/// The user and password of a credentials file (`USER:PASSWORD`, one line).
pub fn read_credentials(path: &Path) -> anyhow::Result<(String, String)> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| anyhow::anyhow!("--credentials {}: cannot read it: {e}", path.display()))?;
    match text.trim().split_once(':') {
        Some((user, password)) if !user.is_empty() && !password.is_empty() && !text.trim().contains('\n') => {
            Ok((user.to_string(), password.to_string()))
        }
        _ => bail!("--credentials {}: the file must hold one line USER:PASSWORD", path.display()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flags_land_in_the_zenoh_config() {
        let connection = Connection {
            mode: Some(Mode::Client),
            connect: vec!["tcp/127.0.0.1:7447".into()],
            cfg: vec!["timestamping/enabled:false".into()],
            ..Connection::default()
        };
        let config = connection.zenoh_config(Mode::Peer).unwrap();
        assert_eq!(config.get_json("mode").unwrap(), "\"client\"");
        assert_eq!(config.get_json("connect/endpoints").unwrap(), "[\"tcp/127.0.0.1:7447\"]");
        assert_eq!(config.get_json("scouting/multicast/enabled").unwrap(), "false");
    }

    #[test]
    fn a_process_told_where_the_router_is_joins_as_its_client() {
        let connect = vec!["tcp/127.0.0.1:7447".to_string()];
        let told = Connection { connect: connect.clone(), ..Connection::default() };
        assert_eq!(told.mode(Mode::Peer), Mode::Client);
        assert_eq!(told.zenoh_config(Mode::Peer).unwrap().get_json("mode").unwrap(), "\"client\"");
        assert_eq!(Connection::default().mode(Mode::Peer), Mode::Peer);
        assert_eq!(told.mode(Mode::Router), Mode::Router, "a router connecting to another stays a router");
        let asked = Connection { mode: Some(Mode::Peer), connect, ..Connection::default() };
        assert_eq!(asked.mode(Mode::Peer), Mode::Peer);
    }

    #[test]
    fn credentials_come_from_a_file_and_a_bad_one_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let good = dir.path().join("actor.cred");
        std::fs::write(&good, "actor:s3cret\n").unwrap();
        let connection = Connection { credentials: Some(good), ..Connection::default() };
        let config = connection.zenoh_config(Mode::Client).unwrap();
        assert_eq!(config.get_json("transport/auth/usrpwd/user").unwrap(), "\"actor\"");
        let bad = dir.path().join("bad.cred");
        std::fs::write(&bad, "no colon here").unwrap();
        let error = read_credentials(&bad).unwrap_err().to_string();
        assert!(error.contains("bad.cred") && error.contains("USER:PASSWORD"), "{error}");
        let error = read_credentials(&dir.path().join("missing")).unwrap_err().to_string();
        assert!(error.contains("missing: cannot read it"), "{error}");
    }

    #[test]
    fn bad_passthrough_names_the_flag() {
        let connection = Connection { cfg: vec!["no-colon".into()], ..Connection::default() };
        let error = connection.zenoh_config(Mode::Peer).unwrap_err().to_string();
        assert!(error.contains("--cfg `no-colon`"), "{error}");
        let connection = Connection { cfg: vec!["nonsense/key:1".into()], ..Connection::default() };
        assert!(connection.zenoh_config(Mode::Peer).unwrap_err().to_string().contains("--cfg"));
    }

    #[test]
    fn a_malformed_endpoint_is_named_with_its_flag_and_the_form_it_needs() {
        for (connect, listen, flag) in
            [(vec!["127.0.0.1:7447"], vec![], "--connect"), (vec![], vec!["tcp"], "--listen")]
        {
            let connection = Connection {
                connect: connect.iter().map(|s| s.to_string()).collect(),
                listen: listen.iter().map(|s| s.to_string()).collect(),
                ..Connection::default()
            };
            let error = connection.zenoh_config(Mode::Peer).unwrap_err().to_string();
            assert!(error.starts_with(&format!("{flag} `")), "{error}");
            assert!(error.contains("PROTOCOL/ADDRESS") && !error.contains(".rs:"), "{error}");
        }
    }
}
