//! What `Server::publish` costs the pipeline: N DIST objects published to K connected clients
//! (one of which never reads), timed on the publisher's side only.
//!
//! Run: `cargo run --release --example socket_publish [N] [K]` (defaults 200000, 4).

use std::time::Instant;

use m6e_track::output::objects::{Dist, TrackState};
use m6e_track::output::{Object, Server, ServerOptions};
use tokio::io::AsyncReadExt;

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    let mut args = std::env::args().skip(1);
    let n: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(200_000);
    let k: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(4);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bench.sock");
    let server = Server::bind(&path, ServerOptions::default()).unwrap();
    let _stalled = tokio::net::UnixStream::connect(&path).await.unwrap();
    let mut readers = Vec::new();
    for _ in 1..k {
        let mut s = tokio::net::UnixStream::connect(&path).await.unwrap();
        readers.push(tokio::spawn(async move {
            let mut buf = vec![0u8; 65536];
            let mut total = 0usize;
            while let Ok(m) = s.read(&mut buf).await {
                if m == 0 {
                    break;
                }
                total += m;
            }
            total
        }));
    }
    while server.clients() < k {
        tokio::task::yield_now().await;
    }
    let mut obj = Dist {
        pair: "gripper".into(),
        t: 0.0,
        time: None,
        d: 0.1234,
        d_sd: 0.002,
        v: -0.01,
        v_sd: 0.003,
        state: TrackState::Tracking,
        hyp: 3,
        hyps: 50,
        conf: 0.87,
        rssi: -58,
        phase: 120,
        freq: 867_500,
        ant: 1,
    };
    let start = Instant::now();
    for i in 0..n {
        obj.t = i as f64 * 1e-3;
        server.publish(&Object::Dist(obj.clone()));
    }
    let took = start.elapsed();
    println!(
        "publish: {n} DIST objects to {k} clients (1 never reads) in {took:?}: {:.0} ns/object on the publisher's side",
        took.as_nanos() as f64 / n as f64
    );
    server.shutdown().await;
    let mut bytes = 0;
    for r in readers {
        bytes += r.await.unwrap();
    }
    println!("reading clients received {bytes} bytes in total (they miss objects when the publisher outruns them)");
}
