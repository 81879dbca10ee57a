//! The broker's side: the MQTT client's event loop in a task of its own (its `poll` is not to be
//! cancelled mid-way), reconnecting with backoff, and telling the bridge loop what happened.

use rumqttc::{
    ConnectReturnCode, ConnectionError, Event, EventLoop, MqttOptions, Outgoing, Request,
};
use tokio::sync::mpsc;

use super::backoff::default_backoff;
use super::settings::Settings;
use super::topics::Message;

/// What the broker side tells the bridge loop.
#[derive(Debug)]
pub enum FromBroker {
    /// The broker accepted the connection.
    Connected,
    /// The connection broke or could not be made.
    Lost {
        /// For the log and the user.
        why: String,
        /// A refused login or a certificate problem: retrying the same will not help.
        refused: bool,
        /// What the client had taken but not delivered: to send again.
        requeue: Vec<Message>,
    },
    /// Our DISCONNECT went out: the bridge may exit.
    Closed,
}

/// The client's options: id, keep-alive, login, TLS, and the last will `offline`.
pub fn options(s: &Settings, will_topic: &str) -> MqttOptions {
    use rumqttc::{LastWill, QoS, TlsConfiguration, Transport};
    let mut o = MqttOptions::new(&s.client_id, &s.broker.host, s.broker.port);
    o.set_keep_alive(s.keep_alive);
    o.set_clean_session(true);
    // A DEVICES reply can be a few kB; rumqttc's default limit is 10 kB.
    o.set_max_packet_size(256 * 1024, 256 * 1024);
    o.set_last_will(LastWill::new(will_topic, "offline", QoS::AtLeastOnce, true));
    if let Some((user, password)) = &s.login {
        o.set_credentials(user, password);
    }
    if let Some(tls) = &s.tls {
        o.set_transport(Transport::tls_with_config(TlsConfiguration::Rustls(
            tls.clone(),
        )));
    }
    o
}

/// Runs the event loop until our DISCONNECT is out or the bridge loop is gone.
pub async fn run(mut events: EventLoop, to_bridge: mpsc::Sender<FromBroker>) {
    let mut backoff = default_backoff();
    loop {
        let report = match events.poll().await {
            Ok(Event::Incoming(rumqttc::Packet::ConnAck(_))) => {
                backoff.reset();
                FromBroker::Connected
            }
            Ok(Event::Outgoing(Outgoing::Disconnect)) => {
                let _ = to_bridge.send(FromBroker::Closed).await;
                return;
            }
            Ok(_) => continue,
            Err(e) => {
                let (why, refused) = describe(&e);
                // rumqttc would resend these only into a session the broker kept; the bridge's
                // queue resends them into any.
                let requeue = events
                    .pending
                    .drain(..)
                    .filter_map(|r| match r {
                        Request::Publish(p) => Some(Message {
                            topic: p.topic,
                            payload: p.payload.to_vec(),
                            qos: p.qos,
                            retain: p.retain,
                        }),
                        _ => None,
                    })
                    .collect();
                let lost = FromBroker::Lost {
                    why,
                    refused,
                    requeue,
                };
                if to_bridge.send(lost).await.is_err() {
                    return;
                }
                tokio::time::sleep(backoff.next_delay()).await;
                continue;
            }
        };
        if to_bridge.send(report).await.is_err() {
            return;
        }
    }
}

/// A connection error for the log, and whether the broker refused us (login, certificate)
/// rather than being away.
pub fn describe(e: &ConnectionError) -> (String, bool) {
    match e {
        ConnectionError::ConnectionRefused(code) => {
            let (what, refused) = match code {
                ConnectReturnCode::BadUserNamePassword => (
                    "bad username or password (mqtt.username, mqtt.password_file)",
                    true,
                ),
                ConnectReturnCode::NotAuthorized => {
                    ("not authorised (mqtt.username, mqtt.password_file)", true)
                }
                ConnectReturnCode::BadClientId => ("client id refused (mqtt.client_id)", true),
                ConnectReturnCode::RefusedProtocolVersion => ("MQTT 3.1.1 not supported", true),
                ConnectReturnCode::ServiceUnavailable => ("service unavailable", false),
                ConnectReturnCode::Success => ("no reason given", false),
            };
            (
                format!("the broker refused the connection: {what}"),
                refused,
            )
        }
        ConnectionError::Tls(t) => {
            let rustls_error = match t {
                rumqttc::TlsError::TLS(r) => Some(r),
                rumqttc::TlsError::Io(io) => io.get_ref().and_then(|i| i.downcast_ref()),
                _ => None,
            };
            match rustls_error {
                Some(r @ rustls::Error::InvalidCertificate(_)) => (
                    format!("TLS: the broker's certificate is not trusted: {r} (mqtt.ca_file)"),
                    true,
                ),
                Some(r @ rustls::Error::AlertReceived(_)) => (
                    format!("TLS: the broker refused the handshake: {r} (mqtt.cert_file, mqtt.key_file)"),
                    true,
                ),
                Some(r) => (format!("TLS: {r}"), false),
                None => (format!("TLS: {t}"), matches!(t, rumqttc::TlsError::DNSName(_))),
            }
        }
        ConnectionError::Io(io) => {
            // tokio-rustls reports handshake failures as I/O errors that carry the TLS error.
            if let Some(r) = io.get_ref().and_then(|i| i.downcast_ref::<rustls::Error>()) {
                let refused = matches!(
                    r,
                    rustls::Error::InvalidCertificate(_) | rustls::Error::AlertReceived(_)
                );
                return (format!("TLS: {r}"), refused);
            }
            (format!("{io}"), false)
        }
        other => (other.to_string(), false),
    }
}
