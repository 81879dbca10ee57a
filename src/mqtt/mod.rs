//! `m6e-track mqtt`: a bridge from the daemon's UNIX socket to an MQTT broker, so that the
//! daemon itself keeps no network socket and many readers meet on one broker (README "Many
//! readers").
//!
//! - [`settings`]: the `[mqtt]` table and the command line, resolved (password, TLS files read).
//! - [`topics`]: which topic, QoS and retain flag each object gets.
//! - [`queue`]: the bounded queue while the broker is away (oldest `DIST` dropped first);
//!   [`thin`]: `dist_min_interval_ms`.
//! - [`daemon_link`] / [`broker_link`]: the two connections, each reconnecting with backoff.
//! - [`bridge`]: the loop between them, availability and the bridge's own state.

pub mod backoff;
pub mod bridge;
pub mod broker_link;
pub mod daemon_link;
pub mod queue;
pub mod settings;
pub mod thin;
pub mod tls;
pub mod topics;

use std::path::PathBuf;

/// Publishes every estimate of one reader's daemon to an MQTT broker.
///
/// Topics, under PREFIX/READER: PAIR/dist (each DIST, QoS mqtt.dist_qos), PAIR/state (PAIR,
/// retained), device (DEVICE, retained), notice (STATUS), bridge (this bridge's state,
/// retained), availability ("online" while connected to both the broker and the daemon, else
/// "offline"; retained; the last will). Both connections are retried with backoff; while the
/// broker is away up to mqtt.queue messages are kept (the oldest DIST dropped first).
///
/// Exit codes: 0 stopped by SIGTERM/SIGINT; 2 a bad configuration, or the broker refused the
/// first connection (login, certificate); 1 another failure.
#[derive(Debug, clap::Args)]
pub struct MqttArgs {
    /// The TOML configuration (its [mqtt] table, and [output] socket). Default:
    /// /etc/m6e-track/m6e-track.toml if present, else built-in defaults.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// The daemon's socket (default: the configuration's output.socket).
    #[arg(long, value_name = "PATH")]
    pub socket: Option<PathBuf>,
    /// mqtt://host:port or mqtts://host:port (overrides mqtt.broker).
    #[arg(long, value_name = "URL")]
    pub broker: Option<String>,
    /// First topic level(s) (overrides mqtt.prefix).
    #[arg(long, value_name = "PREFIX")]
    pub prefix: Option<String>,
    /// This reader's topic level (overrides mqtt.reader; default: the host name).
    #[arg(long, value_name = "NAME")]
    pub reader: Option<String>,
    /// MQTT client id (overrides mqtt.client_id; default m6e-track-READER).
    #[arg(long, value_name = "ID")]
    pub client_id: Option<String>,
}

/// Exit codes (docs/interfaces.md).
const EXIT_RUNTIME: u8 = 1;
const EXIT_USAGE: u8 = 2;

impl MqttArgs {
    /// Runs the bridge; returns the process exit code.
    pub fn run(&self) -> u8 {
        let loaded = match crate::config::load(self.config.as_deref(), None) {
            Ok(l) => l,
            Err(e) => {
                crate::say!("{e}");
                return EXIT_USAGE;
            }
        };
        crate::logging::apply_level(loaded.config.log.level);
        let mqtt = loaded.config.mqtt.as_deref().cloned().unwrap_or_default();
        let over = settings::Overrides {
            socket: self.socket.clone(),
            broker: self.broker.clone(),
            prefix: self.prefix.clone(),
            reader: self.reader.clone(),
            client_id: self.client_id.clone(),
        };
        let settings = match settings::Settings::resolve(&mqtt, &loaded.config.output.socket, &over)
        {
            Ok(s) => s,
            Err(e) => {
                crate::say!("m6e-track mqtt: {}: {e}", loaded.source);
                return EXIT_USAGE;
            }
        };
        let runtime = match tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
        {
            Ok(r) => r,
            Err(e) => {
                crate::say!("m6e-track mqtt: starting the runtime: {e}");
                return EXIT_RUNTIME;
            }
        };
        match runtime.block_on(bridge::run(settings)) {
            bridge::Exit::Stopped => 0,
            bridge::Exit::Refused(why) => {
                crate::say!("m6e-track mqtt: {why}");
                EXIT_USAGE
            }
            bridge::Exit::Failed(why) => {
                crate::say!("m6e-track mqtt: {why}");
                EXIT_RUNTIME
            }
        }
    }
}
