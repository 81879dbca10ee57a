//! Streaming: every chunk goes to the reads stage (through the session's tap) until the module
//! resets (unsolicited 0x04), stops on its own, goes silent, or the line fails; or until the
//! daemon shuts down, which sends the stop command and waits for its acknowledgement
//! (docs/protocol.md 5.6).

use std::time::Duration;

use tokio::sync::watch;

use super::error::{ReaderError, TransportError};
use super::link::Port;
use super::session::{is_stop_ack, Session};
use crate::mercury::opcode as op;

/// How streaming ended without an error.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stopped {
    /// The stop acknowledgement came within the stop timeout.
    pub acked: bool,
}

/// Resolves once `shutdown` holds `true` (never, if its sender is gone without saying so).
pub async fn wait_shutdown(shutdown: &mut watch::Receiver<bool>) {
    loop {
        if *shutdown.borrow_and_update() {
            return;
        }
        if shutdown.changed().await.is_err() {
            std::future::pending::<()>().await;
        }
    }
}

/// Reads the stream until something ends it. `silence`: no complete frame for this long
/// means the module or the line is gone (a healthy module sends an end-of-cycle frame per
/// search cycle, docs/protocol.md 5.3).
pub async fn run<P: Port>(
    s: &mut Session<'_, P>,
    silence: Duration,
    stop_timeout: Duration,
    shutdown: &mut watch::Receiver<bool>,
) -> Result<Stopped, ReaderError> {
    // One future for the whole stream (not one per frame, each registering with the channel).
    let mut stop = std::pin::pin!(wait_shutdown(shutdown));
    loop {
        s.forward_events();
        let deadline = s.last_frame_at() + silence;
        let frame = tokio::select! {
            biased;
            () = &mut stop => {
                let acked = s.stop_and_drain(stop_timeout).await?;
                return Ok(Stopped { acked });
            }
            f = s.next_frame(deadline) => f?,
        };
        let Some(frame) = frame else {
            return Err(TransportError::Silence {
                ms: silence.as_millis() as u64,
            }
            .into());
        };
        match frame.frame().opcode() {
            op::BOOT_FIRMWARE => {
                s.forward_events();
                return Err(ReaderError::Reset {
                    during: "while streaming",
                });
            }
            op::MULTI_PROTOCOL_TAG_OP if is_stop_ack(&frame) => {
                s.forward_events();
                return Err(ReaderError::Protocol(
                    "the module stopped streaming on its own".into(),
                ));
            }
            _ => {}
        }
    }
}
