//! Probe, boot and configure (docs/protocol.md 8), then start continuous reading (5.1).
//!
//! [`StartPlan::from_config`] checks what needs no module (a region, hop-table channels inside
//! the region's band) before any port is opened; [`start`] checks the rest against what the
//! module reports (power limits from `62 01`, antenna ports of its model, Gen2 support).

use std::time::Duration;

use super::error::{ReaderError, TransportError};
use super::link::Port;
use super::session::{command_name, Session};
use super::DriverOptions;
use crate::config::Config;
use crate::mercury::commands::{Command, ContinuousRead, Gen2Target, PROTOCOL_GEN2};
use crate::mercury::frame::OwnedFrame;
use crate::mercury::responses::{
    expect_reply, CurrentProgram, Model, PowerLimits, ResponseData, VersionInfo,
};
use crate::mercury::status::DeviceError;
use crate::mercury::stream::StreamMessage;

/// The Mercury API's baud probe list, in its order (docs/protocol.md 1, 8).
pub const PROBE_BAUDS: &[u32] = &[
    9600, 115_200, 921_600, 19200, 38400, 57600, 230_400, 460_800,
];

/// How many times a start is retried on one connection after the module turned out to be
/// streaming or reset during it.
const START_ATTEMPTS: u32 = 3;

/// What the daemon will ask of the module, from the configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct StartPlan {
    pub region: u8,
    pub region_name: String,
    pub power_dbm: f64,
    pub antennas: Vec<u8>,
    /// Empty: the region's own hop table.
    pub freqs_khz: Vec<u32>,
    pub session: u8,
    pub target: Gen2Target,
    /// The host baud rate to run at.
    pub baud: u32,
    pub read: ContinuousRead,
}

impl StartPlan {
    /// The plan for `config`; refuses a missing or unknown region and a channel outside the
    /// region's band (config's `validate_for_live` covers the region's presence too).
    pub fn from_config(config: &Config, opts: &DriverOptions) -> Result<StartPlan, ReaderError> {
        let r = &config.reader;
        let Some(name) = r.region.clone() else {
            return Err(ReaderError::Refused(
                "reader.region is not set: the module must not transmit without a region".into(),
            ));
        };
        let Some(region) = r.region_code() else {
            return Err(ReaderError::Refused(format!(
                "reader.region = \"{name}\" is not a Mercury region"
            )));
        };
        for &f in &r.frequencies_khz {
            if let Err(bands) = crate::mercury::commands::region::check_channel(&name, f) {
                return Err(ReaderError::Refused(format!(
                    "reader.frequencies_khz: {f} kHz is outside region {name} ({bands})"
                )));
            }
        }
        let target = match config.reader.target {
            crate::config::Target::A => Gen2Target::A,
            crate::config::Target::B => Gen2Target::B,
            crate::config::Target::AB => Gen2Target::AB,
            crate::config::Target::BA => Gen2Target::BA,
        };
        Ok(StartPlan {
            region,
            region_name: name,
            power_dbm: r.power_dbm,
            antennas: r.antennas.clone(),
            freqs_khz: r.frequencies_khz.clone(),
            session: r.session.code(),
            target,
            baud: config.serial.baud,
            read: ContinuousRead {
                cycle_ms: opts.cycle_ms,
                metadata_flags: opts.metadata_flags,
                ..ContinuousRead::default()
            },
        })
    }
}

/// What the module told us during a successful start.
#[derive(Debug, Clone, PartialEq)]
pub struct Started {
    pub version: VersionInfo,
    pub limits: PowerLimits,
    /// The module's baud rate when we found it.
    pub probed_baud: u32,
    /// The baud rate we run at.
    pub baud: u32,
    /// It was in the bootloader and we booted the firmware.
    pub booted_firmware: bool,
    /// It was streaming and we stopped it first.
    pub was_streaming: bool,
}

/// Antenna ports of a module family (docs/protocol.md 9); `None` where not known.
pub fn antenna_ports(model: Model) -> Option<u8> {
    match model {
        Model::M6e | Model::M6eI => Some(4),
        Model::M6eMicro => Some(2),
        Model::M6eNano => Some(1),
        _ => None,
    }
}

/// The whole sequence on an open connection; retried from the probe if the module turns out
/// to be streaming (stopped and drained first) or resets meanwhile.
pub async fn start<P: Port>(
    s: &mut Session<'_, P>,
    plan: &StartPlan,
    opts: &DriverOptions,
) -> Result<Started, ReaderError> {
    let mut was_streaming = false;
    let mut attempt = 0;
    loop {
        attempt += 1;
        match sequence(s, plan, opts).await {
            Err(ReaderError::Streaming { opcode, during }) if attempt < START_ATTEMPTS => {
                tracing::info!(
                    "the module is already streaming (0x{opcode:02X} frames while {during}): \
                     stopping it"
                );
                was_streaming = true;
                let acked = s.stop_and_drain(opts.stop_timeout).await?;
                if !acked {
                    tracing::warn!("no stop acknowledgement within {:?}", opts.stop_timeout);
                }
            }
            Err(ReaderError::Reset { during }) if attempt < START_ATTEMPTS => {
                tracing::info!("the module reset {during}: starting over");
            }
            Err(e) => return Err(e),
            Ok(mut started) => {
                started.was_streaming = was_streaming;
                return Ok(started);
            }
        }
    }
}

/// The data of a successful reply to `cmd`, or the device's status as an error.
pub async fn exchange<P: Port>(
    s: &mut Session<'_, P>,
    cmd: &Command,
    timeout: Duration,
) -> Result<OwnedFrame, ReaderError> {
    let frame = s.command(cmd, timeout).await?;
    expect_reply(&frame.frame(), cmd.opcode())?;
    Ok(frame)
}

/// A set command whose refusal means the configuration asks what the module does not allow.
async fn set_or_refuse<P: Port>(
    s: &mut Session<'_, P>,
    cmd: &Command,
    timeout: Duration,
    refusals: &[u16],
    what: impl FnOnce() -> String,
) -> Result<(), ReaderError> {
    match exchange(s, cmd, timeout).await {
        Err(ReaderError::Device(DeviceError { status, .. })) if refusals.contains(&status.0) => {
            Err(ReaderError::Refused(format!(
                "{}: the module refused {} with status {status}",
                what(),
                command_name(cmd)
            )))
        }
        r => r.map(|_| ()),
    }
}

/// The module as found: what a host learns before it configures anything.
#[derive(Debug, Clone, PartialEq)]
pub struct Identified {
    /// The rate it answered at.
    pub baud: u32,
    pub version: VersionInfo,
    /// It was in the bootloader and the application was booted.
    pub booted_firmware: bool,
    /// It was streaming and was stopped first.
    pub was_streaming: bool,
}

/// Finds the module's baud rate (trying `baud` first), stops a stream a previous host left
/// running, and boots the application out of the bootloader if needed (docs/protocol.md 8 steps
/// 1-2). Nothing is configured and nothing transmits.
pub async fn identify<P: Port>(
    s: &mut Session<'_, P>,
    baud: u32,
    opts: &DriverOptions,
) -> Result<Identified, ReaderError> {
    let mut was_streaming = false;
    let mut attempt = 0;
    loop {
        attempt += 1;
        let found = async {
            let (probed, version) = probe_at(s, baud, opts).await?;
            let (version, booted) = boot_application(s, version, opts).await?;
            Ok::<_, ReaderError>((probed, version, booted))
        }
        .await;
        match found {
            Err(ReaderError::Streaming { .. }) if attempt < START_ATTEMPTS => {
                was_streaming = true;
                s.stop_and_drain(opts.stop_timeout).await?;
            }
            Err(ReaderError::Reset { .. }) if attempt < START_ATTEMPTS => {}
            Err(e) => return Err(e),
            Ok((baud, version, booted_firmware)) => {
                return Ok(Identified {
                    baud,
                    version,
                    booted_firmware,
                    was_streaming,
                })
            }
        }
    }
}

/// Get Current Program; in the bootloader, Boot Firmware (its reply is the version).
async fn boot_application<P: Port>(
    s: &mut Session<'_, P>,
    mut version: VersionInfo,
    opts: &DriverOptions,
) -> Result<(VersionInfo, bool), ReaderError> {
    let frame = exchange(s, &Command::GetCurrentProgram, opts.command_timeout).await?;
    let program = CurrentProgram::parse(frame.frame().data())?;
    if !program.in_bootloader() {
        return Ok((version, false));
    }
    tracing::info!("the module is in its bootloader: booting the firmware");
    let frame = exchange(s, &Command::BootFirmware, opts.boot_timeout).await?;
    match StreamMessage::parse(&frame.frame()) {
        Ok(StreamMessage::Boot(v)) => version = v,
        _ => version = VersionInfo::parse(frame.frame().data())?,
    }
    Ok((version, true))
}

/// Get Version at the configured rate twice, then the probe list, flushing input before each
/// try; a timeout means the wrong rate (docs/protocol.md 8 step 1).
async fn probe<P: Port>(
    s: &mut Session<'_, P>,
    plan: &StartPlan,
    opts: &DriverOptions,
) -> Result<(u32, VersionInfo), ReaderError> {
    probe_at(s, plan.baud, opts).await
}

async fn probe_at<P: Port>(
    s: &mut Session<'_, P>,
    baud: u32,
    opts: &DriverOptions,
) -> Result<(u32, VersionInfo), ReaderError> {
    let plan_baud = baud;
    let mut rates = vec![plan_baud, plan_baud];
    rates.extend(opts.probe_bauds.iter().filter(|&&b| b != plan_baud));
    let mut tried = Vec::new();
    let mut i = 0;
    let mut boot_retries = 0;
    while i < rates.len() {
        let baud = rates[i];
        s.port_mut()
            .set_baud(baud)
            .map_err(|source| TransportError::Io {
                op: "set baud rate",
                source,
            })?;
        s.clear_input()?;
        if !tried.contains(&baud) {
            tried.push(baud);
        }
        match s.command(&Command::GetVersion, opts.probe_timeout).await {
            Ok(frame) => {
                let data = expect_reply(&frame.frame(), Command::GetVersion.opcode())?;
                return Ok((baud, VersionInfo::parse(data)?));
            }
            Err(ReaderError::Transport(TransportError::Timeout { .. })) => i += 1,
            // A boot frame: the module just reset; ask again at the same rate.
            Err(ReaderError::Reset { .. }) if boot_retries < 2 => boot_retries += 1,
            Err(e) => return Err(e),
        }
    }
    Err(TransportError::NoAnswer { tried }.into())
}

async fn sequence<P: Port>(
    s: &mut Session<'_, P>,
    plan: &StartPlan,
    opts: &DriverOptions,
) -> Result<Started, ReaderError> {
    let t = opts.command_timeout;
    let (probed_baud, version) = probe(s, plan, opts).await?;
    tracing::debug!(
        "module answers at {probed_baud} baud: {} firmware {}",
        version.model().name(),
        version.firmware_string()
    );

    // 2. Bootloader? Then boot the application firmware (its reply is the version).
    let (version, booted_firmware) = boot_application(s, version, opts).await?;

    // 5. The configured rate, if the module runs at another (reply at the old rate).
    let mut baud = probed_baud;
    if plan.baud != probed_baud {
        exchange(s, &Command::SetBaudRate { baud: plan.baud }, t).await?;
        s.port_mut()
            .set_baud(plan.baud)
            .map_err(|source| TransportError::Io {
                op: "set baud rate",
                source,
            })?;
        s.clear_input()?;
        baud = plan.baud;
        exchange(s, &Command::GetVersion, t).await?;
    }

    // What the module allows.
    let frame = exchange(s, &Command::GetReadPowerLimits, t).await?;
    let limits = PowerLimits::parse(frame.frame().data())?;
    check_module(plan, &version, &limits)?;

    // Configure (docs/protocol.md 8, minimum sequence, plus hop table and Gen2 settings).
    let region = format!("reader.region = \"{}\"", plan.region_name);
    set_or_refuse(
        s,
        &Command::SetRegion {
            region: plan.region,
        },
        t,
        &[0x010B, 0x0105],
        || region.clone(),
    )
    .await?;
    exchange(s, &Command::set_protocol_gen2(), t).await?;
    set_or_refuse(
        s,
        &Command::SetAntennaSearchList {
            ports: plan.antennas.iter().map(|&a| (a, a)).collect(),
        },
        t,
        &[0x0105, 0x0507],
        || format!("reader.antennas = {:?}", plan.antennas),
    )
    .await?;
    set_or_refuse(
        s,
        &Command::set_read_power_dbm(plan.power_dbm),
        t,
        &[0x0103, 0x0106, 0x0105],
        || format!("reader.power_dbm = {}", plan.power_dbm),
    )
    .await?;
    if !plan.freqs_khz.is_empty() {
        set_or_refuse(
            s,
            &Command::SetFrequencyHopTable {
                freqs_khz: plan.freqs_khz.clone(),
            },
            t,
            &[0x0104, 0x0105, 0x0500],
            || format!("reader.frequencies_khz = {:?}", plan.freqs_khz),
        )
        .await?;
    }
    exchange(s, &Command::set_gen2_session(plan.session), t).await?;
    exchange(s, &Command::set_gen2_target(plan.target), t).await?;
    exchange(s, &Command::set_read_filter(false), t).await?;

    // Start continuous reading: the reply is the start acknowledgement (5.1).
    let frame = exchange(s, &Command::StartContinuousRead(plan.read), t).await?;
    if frame.frame().data().first() != Some(&0x01) {
        return Err(ReaderError::Protocol(format!(
            "the reply to {} is not a start acknowledgement: {:?}",
            command_name(&Command::StartContinuousRead(plan.read)),
            frame.frame()
        )));
    }
    Ok(Started {
        version,
        limits,
        probed_baud,
        baud,
        booted_firmware,
        was_streaming: false,
    })
}

/// The configuration against what the module reports.
pub fn check_module(
    plan: &StartPlan,
    version: &VersionInfo,
    limits: &PowerLimits,
) -> Result<(), ReaderError> {
    let model = version.model();
    if !limits.allows_dbm(plan.power_dbm) {
        return Err(ReaderError::Refused(format!(
            "reader.power_dbm = {} dBm is outside what this {} allows ({:.2}..={:.2} dBm)",
            plan.power_dbm,
            model.name(),
            f64::from(limits.min_cdbm) / 100.0,
            f64::from(limits.max_cdbm) / 100.0
        )));
    }
    if let Some(ports) = antenna_ports(model) {
        if let Some(&a) = plan.antennas.iter().find(|&&a| a > ports) {
            return Err(ReaderError::Refused(format!(
                "reader.antennas: antenna {a} does not exist on an {} ({ports} port{})",
                model.name(),
                if ports == 1 { "" } else { "s" }
            )));
        }
    }
    if version.protocols != 0 && !version.supports_protocol(PROTOCOL_GEN2 as u8) {
        return Err(ReaderError::Refused(format!(
            "this {} does not support Gen2 (protocol mask 0x{:08X})",
            model.name(),
            version.protocols
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(region: Option<&str>, freqs: Vec<u32>) -> Config {
        let mut c = Config::default();
        c.reader.region = region.map(str::to_string);
        c.reader.frequencies_khz = freqs;
        c
    }

    #[test]
    fn plan_refuses_no_region_and_channels_outside_the_band() {
        let o = DriverOptions::default();
        let e = StartPlan::from_config(&config(None, vec![]), &o).unwrap_err();
        assert!(e.is_fatal() && e.to_string().contains("reader.region is not set"));
        let e = StartPlan::from_config(&config(Some("EU3"), vec![915_000]), &o).unwrap_err();
        assert_eq!(
            e.to_string(),
            "reader.frequencies_khz: 915000 kHz is outside region EU3 (865600..=867600 kHz)"
        );
        let p = StartPlan::from_config(&config(Some("eu3"), vec![867_500]), &o).unwrap();
        assert_eq!((p.region, p.freqs_khz.as_slice()), (0x08, &[867_500][..]));
    }

    #[test]
    fn module_limits_refuse_power_and_antennas() {
        let o = DriverOptions::default();
        let mut c = config(Some("NA2"), vec![]);
        c.reader.power_dbm = 30.0;
        let plan = StartPlan::from_config(&c, &o).unwrap();
        let mut nano = crate::sim::stream::SIM_VERSION;
        nano.hardware[0] = 0x30;
        let limits = PowerLimits {
            set_cdbm: 2300,
            max_cdbm: 2700,
            min_cdbm: 0,
        };
        let e = check_module(&plan, &nano, &limits).unwrap_err();
        assert_eq!(
            e.to_string(),
            "reader.power_dbm = 30 dBm is outside what this M6e Nano allows (0.00..=27.00 dBm)"
        );
        c.reader.power_dbm = 20.0;
        c.reader.antennas = vec![1, 2];
        let plan = StartPlan::from_config(&c, &o).unwrap();
        let e = check_module(&plan, &nano, &limits).unwrap_err();
        assert!(e
            .to_string()
            .contains("antenna 2 does not exist on an M6e Nano (1 port)"));
        assert!(check_module(&plan, &crate::sim::stream::SIM_VERSION, &limits).is_ok());
    }
}
