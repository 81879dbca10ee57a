//! A subscriber for scripts/mqtt_bench.sh: prints `UNIX_NS TOPIC PAYLOAD` for every message of a
//! topic filter, with a session the broker keeps (QoS 1, clean session off), reconnecting by
//! itself, so that a broker restart loses nothing on this side. Exits after IDLE_S seconds
//! without a message (once one has come).
//!
//! usage: cargo run --release --example mqtt_sub -- PORT FILTER CLIENT_ID IDLE_S

use std::io::Write;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use rumqttc::{Client, Event, MqttOptions, Packet, QoS};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [port, filter, id, idle_s] = &args[..] else {
        eprintln!("usage: mqtt_sub PORT FILTER CLIENT_ID IDLE_S");
        std::process::exit(2);
    };
    let idle = Duration::from_secs_f64(idle_s.parse().expect("IDLE_S"));
    let mut o = MqttOptions::new(id, "127.0.0.1", port.parse().expect("PORT"));
    o.set_clean_session(false);
    o.set_keep_alive(Duration::from_secs(5));
    o.set_max_packet_size(1 << 20, 1 << 20);
    let (client, mut conn) = Client::new(o, 100);
    let mut network = rumqttc::NetworkOptions::new();
    network.set_tcp_nodelay(true);
    conn.eventloop.set_network_options(network);
    let out = std::io::stdout();
    let mut out = std::io::BufWriter::new(out.lock());
    let mut last: Option<Instant> = None;
    loop {
        match conn.recv_timeout(Duration::from_millis(200)) {
            Ok(Ok(Event::Incoming(Packet::ConnAck(_)))) => {
                client
                    .subscribe(filter, QoS::AtLeastOnce)
                    .expect("subscribe");
                eprintln!("ready");
            }
            Ok(Ok(Event::Incoming(Packet::Publish(p)))) => {
                let ns = SystemTime::now()
                    .duration_since(UNIX_EPOCH)
                    .map_or(0, |d| d.as_nanos());
                let _ = writeln!(
                    out,
                    "{ns} {} {}",
                    p.topic,
                    String::from_utf8_lossy(&p.payload)
                );
                let _ = out.flush();
                last = Some(Instant::now());
            }
            Ok(Ok(_)) => {}
            Ok(Err(_)) => std::thread::sleep(Duration::from_millis(50)),
            Err(_) => {}
        }
        if last.is_some_and(|t| t.elapsed() > idle) {
            return;
        }
    }
}
