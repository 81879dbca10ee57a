//! The fake M6e ([`FakeModule`]) behind a pseudo-terminal, as the real binary sees a USB
//! reader: a path (a symlink, as udev's `/dev/m6e`) that appears on [`FakePty::plug`] and
//! goes away on [`FakePty::unplug`] (the master side closes: the daemon's reads fail at once,
//! as when a USB adapter is pulled). The baud rate the host sets on the slave is what the fake
//! compares with its own ([`PtyBaud`]), so a wrong rate is not understood either way.
//!
//! The harness keeps a slave descriptor of its own open while plugged, so the daemon may close
//! and reopen the path (after a reset or silence) and find the same module on it.

use std::io;
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use tokio::task::JoinHandle;
use tokio_serial::{SerialPort, SerialStream};

use super::fake_module::{FakeLog, FakeModule, HostBaud, PtyBaud, ServeEnd};

struct Plugged {
    task: JoinHandle<()>,
    /// Held so that the master does not see a hang-up while the daemon reopens the path.
    _slave: SerialStream,
    slave_path: String,
}

/// One fake module and the path it is plugged in at. Use inside a tokio runtime.
pub struct FakePty {
    fake: Arc<tokio::sync::Mutex<FakeModule>>,
    log: Arc<std::sync::Mutex<FakeLog>>,
    link: PathBuf,
    /// Compare the host's baud rate with the module's.
    model_baud: bool,
    plugged: Option<Plugged>,
}

impl FakePty {
    /// Not plugged yet: `link` does not exist until [`FakePty::plug`].
    pub fn new(fake: FakeModule, link: &Path, model_baud: bool) -> FakePty {
        FakePty {
            log: fake.log(),
            fake: Arc::new(tokio::sync::Mutex::new(fake)),
            link: link.to_path_buf(),
            model_baud,
            plugged: None,
        }
    }

    pub fn fake(&self) -> Arc<tokio::sync::Mutex<FakeModule>> {
        self.fake.clone()
    }

    pub fn log(&self) -> Arc<std::sync::Mutex<FakeLog>> {
        self.log.clone()
    }

    pub fn link(&self) -> &Path {
        &self.link
    }

    /// The pty behind the link now, if plugged.
    pub fn slave_path(&self) -> Option<&str> {
        self.plugged.as_ref().map(|p| p.slave_path.as_str())
    }

    /// A new pty with the module on its master side, and the link pointing at its slave.
    pub fn plug(&mut self) -> io::Result<()> {
        assert!(self.plugged.is_none(), "already plugged");
        let (mut master, slave) = SerialStream::pair().map_err(io::Error::from)?;
        // Not inherited by a daemon the harness spawns: it must see the line go away when the
        // master closes.
        for fd in [master.as_raw_fd(), slave.as_raw_fd()] {
            // SAFETY: setting FD_CLOEXEC on descriptors this function owns.
            if unsafe { libc::fcntl(fd, libc::F_SETFD, libc::FD_CLOEXEC) } != 0 {
                return Err(io::Error::last_os_error());
            }
        }
        let slave_path = slave
            .name()
            .ok_or_else(|| io::Error::other("the pty slave has no name"))?;
        match std::fs::remove_file(&self.link) {
            Err(e) if e.kind() != io::ErrorKind::NotFound => return Err(e),
            _ => {}
        }
        std::os::unix::fs::symlink(&slave_path, &self.link)?;
        let baud: Option<Arc<dyn HostBaud>> = self
            .model_baud
            .then(|| Arc::new(PtyBaud(master.as_raw_fd())) as Arc<dyn HostBaud>);
        let fake = self.fake.clone();
        let task = tokio::spawn(async move {
            let mut f = fake.lock().await;
            f.skip_lost_time();
            loop {
                match f.serve(&mut master, baud.clone()).await {
                    // EIO while nobody has the slave open: serve again.
                    ServeEnd::HostClosed => tokio::time::sleep(Duration::from_millis(20)).await,
                    ServeEnd::ModuleClosed | ServeEnd::WriteFailed => return,
                }
            }
        });
        self.plugged = Some(Plugged {
            task,
            _slave: slave,
            slave_path,
        });
        Ok(())
    }

    /// Pulls the plug: the module task stops, the pty closes, the link goes.
    pub async fn unplug(&mut self) {
        if let Some(p) = self.plugged.take() {
            p.task.abort();
            let _ = p.task.await;
            let _ = std::fs::remove_file(&self.link);
        }
    }

    /// Power off and on (a USB reader unplugged loses power): see [`FakeModule::power_cycle`].
    pub async fn power_cycle(&self) {
        self.fake.lock().await.power_cycle();
    }
}

impl Drop for FakePty {
    fn drop(&mut self) {
        if let Some(p) = self.plugged.take() {
            p.task.abort();
            let _ = std::fs::remove_file(&self.link);
        }
    }
}
