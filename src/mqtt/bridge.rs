//! The bridge loop: lines from the daemon's socket become messages in the queue; the queue goes
//! to the MQTT client while the broker is connected; availability and the bridge's own state
//! follow both connections.

use std::collections::{BTreeMap, HashSet};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use rumqttc::{AsyncClient, ClientError, QoS, Request};
use tokio::signal::unix::{signal, SignalKind};
use tokio::sync::mpsc;

use super::broker_link::{self, FromBroker};
use super::daemon_link::{self, FromDaemon};
use super::queue::Outbox;
use super::settings::Settings;
use super::thin::Thinner;
use super::topics::{Message, Routed, Topics};

/// How a bridge run ended.
#[derive(Debug)]
pub enum Exit {
    /// Stopped by a signal, `offline` published.
    Stopped,
    /// The broker refused the first connection (login, certificate): a configuration problem.
    Refused(String),
    /// Something of the host failed (e.g. no signal handler).
    Failed(String),
}

/// Requests the MQTT client holds between the bridge and the network; the queue is the
/// bridge's, so this is small.
const CLIENT_CHANNEL: usize = 256;

struct Bridge {
    settings: Settings,
    topics: Topics,
    client: AsyncClient,
    outbox: Outbox,
    broker_since: Option<String>,
    ever_connected: bool,
    daemon_since: Option<String>,
    /// The last retained message of each pair-state and device topic, sent again when the
    /// broker comes back (a broker that restarted without persistence forgot them).
    retained: BTreeMap<String, Message>,
    thin: Thinner,
    /// Objects the daemon says this bridge missed (`LAG`).
    missed: u64,
    bad_pairs: HashSet<String>,
    /// The bridge state last published: (dropped, missed).
    reported: Option<(u64, u64)>,
    /// Availability and the bridge's state are to be published (made when sent, so never
    /// stale).
    announce: bool,
    last_broker_problem: Option<String>,
}

/// Runs the bridge until SIGTERM or SIGINT.
pub async fn run(settings: Settings) -> Exit {
    let topics = Topics::new(&settings.prefix, &settings.reader, settings.dist_qos);
    let options = broker_link::options(&settings, &topics.availability());
    let (client, mut events) = AsyncClient::new(options, CLIENT_CHANNEL);
    // Each DIST is a small write of its own: Nagle's algorithm would hold one back until the
    // broker's (delayed) ACK of the previous one, tens of milliseconds.
    let mut network = rumqttc::NetworkOptions::new();
    network.set_tcp_nodelay(true);
    events.set_network_options(network);
    let (broker_tx, mut from_broker) = mpsc::channel(64);
    let (daemon_tx, mut from_daemon) = mpsc::channel(4096);
    tokio::spawn(broker_link::run(events, broker_tx));
    tokio::spawn(daemon_link::run(settings.socket.clone(), daemon_tx));
    let (mut term, mut int) = match (
        signal(SignalKind::terminate()),
        signal(SignalKind::interrupt()),
    ) {
        (Ok(t), Ok(i)) => (t, i),
        (Err(e), _) | (_, Err(e)) => return Exit::Failed(format!("signal handlers: {e}")),
    };
    tracing::info!(
        "bridging {} to {}://{}:{} as {}/{} (client id {})",
        settings.socket.display(),
        if settings.broker.tls { "mqtts" } else { "mqtt" },
        settings.broker.host,
        settings.broker.port,
        settings.prefix,
        settings.reader,
        settings.client_id
    );
    let thin = Thinner::new(settings.dist_min_interval);
    let mut b = Bridge {
        outbox: Outbox::new(settings.queue),
        settings,
        topics,
        client,
        broker_since: None,
        ever_connected: false,
        daemon_since: None,
        retained: BTreeMap::new(),
        thin,
        missed: 0,
        bad_pairs: HashSet::new(),
        reported: None,
        announce: false,
        last_broker_problem: None,
    };
    // While the client's channel is full, retry this often; the state topic at most once a second.
    let mut retry = tokio::time::interval(Duration::from_millis(5));
    let mut housekeeping = tokio::time::interval(Duration::from_secs(1));
    loop {
        tokio::select! {
            Some(ev) = from_broker.recv() => {
                if let Some(exit) = b.on_broker(ev) {
                    return exit;
                }
            }
            Some(ev) = from_daemon.recv() => b.on_daemon(ev),
            _ = retry.tick(), if b.broker_since.is_some() && b.pending() => {}
            _ = housekeeping.tick() => b.report_if_changed(),
            _ = term.recv() => break,
            _ = int.recv() => break,
        }
        b.flush();
    }
    b.shut_down(&mut from_broker).await;
    Exit::Stopped
}

fn now_rfc3339() -> String {
    let us = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as i64);
    crate::output::objects::rfc3339_micros(us, 0)
}

impl Bridge {
    fn on_broker(&mut self, ev: FromBroker) -> Option<Exit> {
        match ev {
            FromBroker::Connected => {
                self.ever_connected = true;
                self.broker_since = Some(now_rfc3339());
                self.last_broker_problem = None;
                let dropped = self.outbox.take_dropped();
                if dropped > 0 {
                    tracing::warn!(
                        "broker connected: {dropped} messages were dropped while it was away \
                         (oldest DIST first; queue bound {}); {} queued to send",
                        self.settings.queue,
                        self.outbox.len()
                    );
                } else {
                    tracing::info!(
                        "broker connected; {} messages queued to send",
                        self.outbox.len()
                    );
                }
                // State first: availability and the bridge (with the drop count), then the
                // retained topics not about to be replaced by a queued message.
                self.announce = true;
                let again: Vec<Message> = self
                    .retained
                    .values()
                    .filter(|m| !self.outbox.has_topic(&m.topic))
                    .cloned()
                    .collect();
                self.outbox.requeue_front(again);
                None
            }
            FromBroker::Lost {
                why,
                refused,
                requeue,
            } => {
                self.outbox.requeue_front(requeue);
                if refused && !self.ever_connected {
                    return Some(Exit::Refused(why));
                }
                if self.broker_since.take().is_some() {
                    tracing::warn!(
                        "broker connection lost: {why}; reconnecting with backoff, keeping up to \
                         {} messages",
                        self.settings.queue
                    );
                } else if self.last_broker_problem.as_deref() != Some(why.as_str()) {
                    if refused {
                        tracing::error!("broker: {why}; retrying with backoff");
                    } else {
                        tracing::warn!("broker unreachable: {why}; retrying with backoff");
                    }
                }
                self.last_broker_problem = Some(why);
                None
            }
            FromBroker::Closed => None,
        }
    }

    fn on_daemon(&mut self, ev: FromDaemon) {
        match ev {
            FromDaemon::Connected => {
                tracing::info!(
                    "connected to the daemon at {}",
                    self.settings.socket.display()
                );
                self.daemon_since = Some(now_rfc3339());
                self.state_changed();
            }
            FromDaemon::Lost(why) => {
                if self.daemon_since.take().is_some() {
                    tracing::warn!("daemon connection lost: {why}; reconnecting with backoff");
                    self.state_changed();
                } else {
                    tracing::warn!("daemon: {why}; retrying with backoff");
                }
            }
            FromDaemon::Line(line) => self.on_line(&line),
        }
    }

    fn on_line(&mut self, line: &str) {
        match self.topics.route(line) {
            Routed::Publish(m) => {
                if m.retain {
                    self.retained.insert(m.topic.clone(), m.clone());
                }
                self.outbox.push(m);
            }
            Routed::Devices(ms) => {
                for m in ms {
                    self.retained.insert(m.topic.clone(), m.clone());
                    self.outbox.push(m);
                }
            }
            Routed::Dist { message, pair, t_s } => {
                if self.thin.keep(&pair, t_s) {
                    self.outbox.push(message);
                }
            }
            Routed::Lag { dropped } => {
                self.missed += dropped;
                tracing::warn!(
                    "the daemon says this bridge missed {dropped} objects (it fell behind the socket)"
                );
            }
            Routed::BadPair { pair, why } => {
                if self.bad_pairs.insert(pair.clone()) {
                    tracing::error!("pair \"{pair}\" is not published: {why}");
                }
            }
            Routed::Ignored(Some(why)) => tracing::warn!("daemon line not published: {why}"),
            Routed::Ignored(None) => {}
        }
    }

    /// Availability or the connections changed: say so when the broker is up.
    fn state_changed(&mut self) {
        self.announce = true;
    }

    fn report_if_changed(&mut self) {
        let now = (self.outbox.dropped_total(), self.missed);
        if self.broker_since.is_some() && self.reported != Some(now) {
            self.announce = true;
        }
    }

    /// Whether anything waits for the broker.
    fn pending(&self) -> bool {
        self.announce || !self.outbox.is_empty()
    }

    fn availability(&self) -> Message {
        let online = self.broker_since.is_some() && self.daemon_since.is_some();
        Message {
            topic: self.topics.availability(),
            payload: if online { "online" } else { "offline" }.into(),
            qos: QoS::AtLeastOnce,
            retain: true,
        }
    }

    fn bridge_state(&mut self) -> Message {
        let dropped = self.outbox.dropped_total();
        self.reported = Some((dropped, self.missed));
        let mut v = serde_json::json!({
            "class": "BRIDGE",
            "reader": self.settings.reader,
            "release": env!("CARGO_PKG_VERSION"),
            "socket": self.settings.socket.display().to_string(),
            "dropped": dropped,
            "missed": self.missed,
            "thinned": self.thin.thinned,
            "queue": self.settings.queue,
        });
        if let Some(t) = &self.broker_since {
            v["connected_since"] = t.clone().into();
        }
        if let Some(t) = &self.daemon_since {
            v["daemon_since"] = t.clone().into();
        }
        Message {
            topic: self.topics.bridge(),
            payload: v.to_string().into_bytes(),
            qos: QoS::AtLeastOnce,
            retain: true,
        }
    }

    /// Hands queued messages to the MQTT client while the broker is connected and its channel
    /// has room.
    fn flush(&mut self) {
        if self.broker_since.is_none() {
            return;
        }
        if self.announce {
            let (a, s) = (self.availability(), self.bridge_state());
            let sent = [a, s].into_iter().all(|m| {
                self.client
                    .try_publish(m.topic, m.qos, m.retain, m.payload)
                    .is_ok()
            });
            if !sent {
                return;
            }
            self.announce = false;
        }
        while let Some(m) = self.outbox.pop_front() {
            match self.client.try_publish(m.topic, m.qos, m.retain, m.payload) {
                Ok(()) => {}
                Err(ClientError::TryRequest(Request::Publish(p)))
                | Err(ClientError::Request(Request::Publish(p))) => {
                    self.outbox.unpop(Message {
                        topic: p.topic,
                        payload: p.payload.to_vec(),
                        qos: p.qos,
                        retain: p.retain,
                    });
                    return;
                }
                Err(e) => {
                    tracing::error!("the MQTT client is gone: {e}");
                    return;
                }
            }
        }
    }

    /// `offline` and the last state, then a clean DISCONNECT (which the broker does not answer
    /// with the will: hence the explicit `offline`).
    async fn shut_down(&mut self, from_broker: &mut mpsc::Receiver<FromBroker>) {
        tracing::info!("stopping: publishing offline");
        self.daemon_since = None;
        self.state_changed();
        self.flush();
        if self.broker_since.is_none() {
            if !self.outbox.is_empty() {
                tracing::warn!(
                    "stopping while the broker is away: {} queued messages are not sent",
                    self.outbox.len()
                );
            }
            return;
        }
        let deadline = tokio::time::Instant::now() + Duration::from_secs(3);
        while self.pending() && tokio::time::Instant::now() < deadline {
            tokio::time::sleep(Duration::from_millis(5)).await;
            self.flush();
        }
        if self.client.try_disconnect().is_err() {
            return;
        }
        let _ = tokio::time::timeout_at(deadline, async {
            while let Some(ev) = from_broker.recv().await {
                if matches!(ev, FromBroker::Closed) {
                    break;
                }
            }
        })
        .await;
    }
}
