//! The signals that stop a run cleanly outside an async runtime (a replay): SIGTERM, SIGINT,
//! SIGQUIT and SIGHUP are caught and noted, and the run asks [`Stop::caught`] between records,
//! so it still prints its summary and removes its socket file. (The live daemon watches its
//! signals on its runtime, [`crate::daemon`].)

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

use signal_hook::consts::{SIGHUP, SIGINT, SIGQUIT, SIGTERM};

/// The signals that stop a replay. A replay has no configuration to reload: SIGHUP (its
/// terminal gone) stops it too.
pub const STOPPING: [i32; 4] = [SIGTERM, SIGINT, SIGQUIT, SIGHUP];

/// The last stopping signal caught, if any.
#[derive(Debug, Clone)]
pub struct Stop(Arc<AtomicUsize>);

impl Stop {
    /// Catches [`STOPPING`] from now on (instead of their default action, death).
    pub fn install() -> std::io::Result<Stop> {
        let caught = Arc::new(AtomicUsize::new(0));
        for sig in STOPPING {
            signal_hook::flag::register_usize(sig, caught.clone(), sig as usize)?;
        }
        Ok(Stop(caught))
    }

    /// The signal caught, if one was.
    pub fn caught(&self) -> Option<i32> {
        match self.0.load(Ordering::SeqCst) {
            0 => None,
            n => Some(n as i32),
        }
    }
}

/// `SIGTERM` for 15, and so on.
pub fn name(sig: i32) -> String {
    match sig {
        SIGTERM => "SIGTERM".into(),
        SIGINT => "SIGINT".into(),
        SIGQUIT => "SIGQUIT".into(),
        SIGHUP => "SIGHUP".into(),
        n => format!("signal {n}"),
    }
}
