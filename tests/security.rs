//! Security of the running daemon (issue 5 item 7), on the real binary: the socket file is
//! mode 0660 and owned by the daemon's user and group (the configuration has no owner keys;
//! under systemd the socket unit sets `SocketUser=`/`SocketGroup=`/`SocketMode=0660`, checked
//! here too); the daemon holds no network socket while it streams (its descriptors against
//! the kernel's TCP/UDP/raw tables); it refuses, with exit status 2 and a message naming the
//! path, a socket path that is a symlink or lies in a directory anyone may write that is not
//! sticky, and serves one in a sticky directory such as /tmp.

use std::collections::HashSet;
use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use m6e_track::mercury::Epc;
use m6e_track::sim::fake_module::{FakeModule, FakeOptions};
use m6e_track::sim::fake_pty::FakePty;

const PROBE: &str = "E28011700000020A0B0C0D01";
const BIN: &str = env!("CARGO_BIN_EXE_m6e-track");

fn config(dir: &Path, port: &Path) -> std::path::PathBuf {
    let cfg = dir.join("m6e-track.toml");
    std::fs::write(
        &cfg,
        format!(
            "[serial]\nport = \"{}\"\n[reader]\nregion = \"EU3\"\npower_dbm = 20.0\n\
             [[pair]]\nname = \"gripper\"\nprobe_epc = \"{PROBE}\"\n",
            port.display()
        ),
    )
    .unwrap();
    cfg
}

fn daemon(cfg: &Path, socket: &Path) -> Child {
    Command::new(BIN)
        .arg("--config")
        .arg(cfg)
        .arg("--socket")
        .arg(socket)
        .env("M6E_TRACK_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn wait_for(what: &str, limit: Duration, f: impl Fn() -> bool) {
    let start = Instant::now();
    while !f() {
        assert!(start.elapsed() < limit, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn stop(mut child: Child) -> std::process::ExitStatus {
    unsafe {
        libc::kill(child.id() as i32, libc::SIGTERM);
    }
    child.wait().unwrap()
}

/// The inodes of the sockets `pid` holds (`/proc/PID/fd` links `socket:[INODE]`).
fn socket_inodes(pid: u32) -> HashSet<u64> {
    std::fs::read_dir(format!("/proc/{pid}/fd"))
        .unwrap()
        .filter_map(|e| std::fs::read_link(e.ok()?.path()).ok())
        .filter_map(|l| {
            let l = l.to_string_lossy().to_string();
            l.strip_prefix("socket:[")?.strip_suffix(']')?.parse().ok()
        })
        .collect()
}

/// Inodes in one of the kernel's socket tables of `pid`'s network namespace; `column` is the
/// inode's (9 for tcp/udp/raw, 6 for unix).
fn table_inodes(pid: u32, table: &str, column: usize) -> HashSet<u64> {
    let Ok(text) = std::fs::read_to_string(format!("/proc/{pid}/net/{table}")) else {
        return HashSet::new();
    };
    text.lines()
        .skip(1)
        .filter_map(|l| l.split_whitespace().nth(column)?.parse().ok())
        .collect()
}

const NETWORK_TABLES: [&str; 8] = [
    "tcp", "tcp6", "udp", "udp6", "raw", "raw6", "udplite", "udplite6",
];

/// `pid`'s sockets that are in a network (IP) table, by table.
fn network_sockets(pid: u32) -> Vec<(&'static str, u64)> {
    let mine = socket_inodes(pid);
    NETWORK_TABLES
        .iter()
        .flat_map(|t| {
            let inodes = table_inodes(pid, t, 9);
            mine.iter()
                .filter(move |i| inodes.contains(i))
                .map(move |&i| (*t, i))
                .collect::<Vec<_>>()
        })
        .collect()
}

#[test]
fn the_network_check_sees_a_tcp_listener_and_a_udp_socket() {
    // The check below must be able to fail: it finds this test process's own IP sockets.
    let tcp = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let udp = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let found = network_sockets(std::process::id());
    assert!(found.iter().any(|(t, _)| *t == "tcp"), "{found:?}");
    assert!(found.iter().any(|(t, _)| *t == "udp"), "{found:?}");
    drop((tcp, udp));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_socket_is_0660_and_ours_and_nothing_is_on_the_network() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("m6e");
    let sock = dir.path().join("m6e.sock");
    let cfg = config(dir.path(), &link);
    let mut pty = FakePty::new(
        FakeModule::new(FakeOptions::stationary(PROBE.parse::<Epc>().unwrap(), 0.1)),
        &link,
        false,
    );
    pty.plug().unwrap();
    let log = pty.log();
    let child = daemon(&cfg, &sock);
    let pid = child.id();
    // Streaming, and a client connected: every descriptor the daemon will hold is open.
    tokio::task::spawn_blocking(move || {
        wait_for("the fake streaming", Duration::from_secs(20), || {
            log.lock().unwrap().tag_frames_written >= 20
        })
    })
    .await
    .unwrap();
    let client = std::os::unix::net::UnixStream::connect(&sock).unwrap();

    let meta = std::fs::symlink_metadata(&sock).unwrap();
    assert!(std::os::unix::fs::FileTypeExt::is_socket(&meta.file_type()));
    assert_eq!(meta.mode() & 0o7777, 0o660, "mode {:o}", meta.mode());
    // SAFETY: getuid/getegid cannot fail.
    let (uid, gid) = unsafe { (libc::getuid(), libc::getegid()) };
    assert_eq!(
        (meta.uid(), meta.gid()),
        (uid, gid),
        "owned by the daemon's user and group"
    );

    let sockets = socket_inodes(pid);
    let unix = table_inodes(pid, "unix", 6);
    let network = network_sockets(pid);
    println!(
        "daemon {pid}: {} sockets, all UNIX: {}, on the network: {network:?}",
        sockets.len(),
        sockets.iter().all(|i| unix.contains(i))
    );
    assert!(network.is_empty(), "IP sockets: {network:?}");
    assert!(
        sockets.len() >= 2,
        "the listener and the client at least: {sockets:?}"
    );
    assert!(
        sockets.iter().all(|i| unix.contains(i)),
        "every socket is a UNIX socket: {sockets:?} vs the unix table"
    );
    drop(client);
    let status = stop(child);
    assert!(status.success(), "{status}");
    pty.unplug().await;
}

#[test]
fn the_socket_unit_sets_mode_and_owner() {
    let unit = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/systemd/m6e-track.socket"
    ))
    .unwrap();
    for line in [
        "SocketMode=0660",
        "SocketUser=m6e-track",
        "SocketGroup=m6e-track",
    ] {
        assert!(unit.lines().any(|l| l.trim() == line), "{line} missing");
    }
    let service = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/systemd/m6e-track.service"
    ))
    .unwrap();
    for line in [
        "PrivateNetwork=yes",
        "IPAddressDeny=any",
        "RestrictAddressFamilies=AF_UNIX",
    ] {
        assert!(service.lines().any(|l| l.trim() == line), "{line} missing");
    }
}

/// Runs the daemon on `socket` (the reader absent: it would retry); it must exit 2 at once
/// with a message containing `expect`.
fn refused(cfg: &Path, socket: &Path, expect: &str) {
    let out = Command::new(BIN)
        .arg("--config")
        .arg(cfg)
        .arg("--socket")
        .arg(socket)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains(expect), "{stderr}");
    assert!(
        stderr.contains(&socket.display().to_string()),
        "names the path: {stderr}"
    );
}

#[test]
fn a_symlink_or_a_world_writable_directory_is_refused_a_sticky_one_is_served() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = config(dir.path(), &dir.path().join("no-reader"));

    // A symlink, whether its target exists or not, is never followed.
    let target = dir.path().join("elsewhere.sock");
    let link = dir.path().join("link.sock");
    std::os::unix::fs::symlink(&target, &link).unwrap();
    refused(&cfg, &link, "is a symbolic link");
    assert!(!target.exists(), "nothing made at the symlink's target");
    assert!(std::fs::symlink_metadata(&link)
        .unwrap()
        .file_type()
        .is_symlink());

    // A directory anyone may write, without the sticky bit.
    let open = dir.path().join("open");
    std::fs::create_dir(&open).unwrap();
    std::fs::set_permissions(&open, std::fs::Permissions::from_mode(0o777)).unwrap();
    let sock = open.join("m6e.sock");
    refused(&cfg, &sock, "writable by anyone and not sticky");
    assert!(!sock.exists());

    // The same with the sticky bit (as /tmp): served, and removed at exit.
    std::fs::set_permissions(&open, std::fs::Permissions::from_mode(0o1777)).unwrap();
    let child = daemon(&cfg, &sock);
    wait_for("the socket", Duration::from_secs(10), || sock.exists());
    std::os::unix::net::UnixStream::connect(&sock).unwrap();
    let status = stop(child);
    assert!(status.success(), "{status}");
    assert!(!sock.exists());
}
