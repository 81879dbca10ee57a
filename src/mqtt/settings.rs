//! What the bridge runs with: the `[mqtt]` table, the command line over it, and the files it
//! names (password, certificates) read up front, so that a mistake is an exit 2 before anything
//! connects.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use rumqttc::QoS;

use crate::config::mqtt::{prefix_problem, topic_level_problem, BrokerUrl, MqttConfig};

/// The bridge's resolved settings.
#[derive(Debug, Clone)]
pub struct Settings {
    pub broker: BrokerUrl,
    pub client_id: String,
    /// Username and password.
    pub login: Option<(String, String)>,
    /// With `mqtts://`.
    pub tls: Option<Arc<rustls::ClientConfig>>,
    pub prefix: String,
    pub reader: String,
    pub dist_qos: QoS,
    pub dist_min_interval: Duration,
    pub keep_alive: Duration,
    pub queue: usize,
    /// The daemon's socket.
    pub socket: PathBuf,
}

/// Overrides from the command line.
#[derive(Debug, Clone, Default)]
pub struct Overrides {
    pub socket: Option<PathBuf>,
    pub broker: Option<String>,
    pub prefix: Option<String>,
    pub reader: Option<String>,
    pub client_id: Option<String>,
}

impl Settings {
    /// `mqtt` (the validated `[mqtt]` table, or its defaults) with `over` applied; `socket` is
    /// the configuration's `output.socket`. The error is one line for the user.
    pub fn resolve(mqtt: &MqttConfig, socket: &Path, over: &Overrides) -> Result<Settings, String> {
        let broker_text = over.broker.as_deref().unwrap_or(&mqtt.broker);
        let broker: BrokerUrl = broker_text.parse().map_err(|e| format!("--broker: {e}"))?;
        let prefix = over.prefix.clone().unwrap_or_else(|| mqtt.prefix.clone());
        if let Some(p) = prefix_problem(&prefix) {
            return Err(format!("--prefix: {p}"));
        }
        let reader = match over.reader.clone().or_else(|| mqtt.reader.clone()) {
            Some(r) => r,
            None => host_name()?,
        };
        if let Some(p) = topic_level_problem(&reader) {
            return Err(format!(
                "reader name (mqtt.reader, --reader, else the host name): {p}"
            ));
        }
        let client_id = over
            .client_id
            .clone()
            .or_else(|| mqtt.client_id.clone())
            .unwrap_or_else(|| format!("m6e-track-{reader}"));
        let login = match &mqtt.username {
            Some(user) => {
                let password = match &mqtt.password_file {
                    Some(path) => read_password(path)?,
                    None => String::new(),
                };
                Some((user.clone(), password))
            }
            None => None,
        };
        let tls = if broker.tls {
            Some(Arc::new(super::tls::client_config(
                mqtt.ca_file.as_deref(),
                mqtt.cert_file.as_deref().zip(mqtt.key_file.as_deref()),
            )?))
        } else {
            if over.broker.is_some() && (mqtt.ca_file.is_some() || mqtt.cert_file.is_some()) {
                return Err(format!(
                    "--broker {broker_text}: mqtt.ca_file and mqtt.cert_file are for TLS (mqtts://)"
                ));
            }
            None
        };
        Ok(Settings {
            broker,
            client_id,
            login,
            tls,
            prefix,
            reader,
            dist_qos: match mqtt.dist_qos {
                0 => QoS::AtMostOnce,
                1 => QoS::AtLeastOnce,
                _ => QoS::ExactlyOnce,
            },
            dist_min_interval: Duration::from_millis(mqtt.dist_min_interval_ms.into()),
            keep_alive: Duration::from_secs(mqtt.keep_alive_s.into()),
            queue: mqtt.queue,
            socket: over.socket.clone().unwrap_or_else(|| socket.to_path_buf()),
        })
    }
}

fn read_password(path: &Path) -> Result<String, String> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("mqtt.password_file {}: {e}", path.display()))?;
    Ok(text.lines().next().unwrap_or("").to_string())
}

/// The kernel's host name (the default reader name).
fn host_name() -> Result<String, String> {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|s| s.trim().to_string())
        .map_err(|e| format!("no mqtt.reader and the host name is unknown: {e}"))
}
