//! `m6e-track info`: what module is on the port, without transmitting. The daemon's own probe
//! finds the baud rate (and stops a stream a previous host left running, and boots the
//! application out of the bootloader), then the module is asked for its serial number
//! (0x10), region (0x67), read power and its limits (0x62 01) and antenna ports (0x61 05).

use std::path::PathBuf;

use clap::Args;
use serde::Serialize;

use super::{ToolError, EXIT_RUNTIME};
use crate::mercury::commands::{region, Command};
use crate::mercury::responses::{AntennaDetection, PowerLimits, RegionReply, ResponseData};
use crate::reader::boot::{antenna_ports, exchange, identify};
use crate::reader::{DriverOptions, ReaderError, Session};

/// Says what reader is on the port: model, hardware and firmware versions, serial number,
/// region, power limits, antenna ports. Does not transmit.
#[derive(Debug, Clone, Args)]
pub struct InfoArgs {
    /// The configuration whose [serial] port and baud to use (default: as the daemon's).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,

    /// The reader's serial device (overrides [serial] port).
    #[arg(long, value_name = "PATH")]
    pub port: Option<PathBuf>,

    /// One JSON object instead of lines.
    #[arg(long)]
    pub json: bool,
}

/// What `info` found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ModuleInfo {
    pub port: String,
    /// The baud rate the module answered at.
    pub baud: u32,
    pub model: String,
    /// Version bytes as dotted hex: hardware, firmware, bootloader; firmware date YYYY-MM-DD.
    pub hardware: String,
    pub firmware: String,
    pub firmware_date: String,
    pub bootloader: String,
    /// `None`: the module does not report one.
    pub serial_number: Option<String>,
    /// The region set now ("none" on a module nobody configured since power-up).
    pub region: String,
    /// Read power now, and the module's limits, dBm.
    pub power_dbm: f64,
    pub min_power_dbm: f64,
    pub max_power_dbm: f64,
    /// Antenna ports of the model (`None`: not known for it).
    pub antenna_ports: Option<u8>,
    /// Ports where the module detects an antenna (`None`: it does not say).
    pub antennas_detected: Option<Vec<u8>>,
    /// Whether the model reports a read's phase (an M6e Nano does not).
    pub reports_phase: bool,
    /// It was in its bootloader and `info` booted the application.
    pub booted_firmware: bool,
    /// It was streaming (a previous host left it so) and `info` stopped it.
    pub was_streaming: bool,
}

impl ModuleInfo {
    /// Lines for a person.
    pub fn text(&self) -> String {
        let mut s = String::new();
        let mut line = |k: &str, v: String| s.push_str(&format!("{k:<12} {v}\n"));
        line(
            "port",
            format!("{} (the module answered at {} baud)", self.port, self.baud),
        );
        line(
            "model",
            format!("{} (hardware {})", self.model, self.hardware),
        );
        line(
            "firmware",
            format!(
                "{} of {}, bootloader {}",
                self.firmware, self.firmware_date, self.bootloader
            ),
        );
        line(
            "serial",
            self.serial_number
                .clone()
                .unwrap_or_else(|| "not reported".into()),
        );
        line(
            "region",
            if self.region == "none" {
                "none set (the daemon sets [reader] region before reading)".into()
            } else {
                self.region.clone()
            },
        );
        line(
            "read power",
            format!(
                "{:.2} dBm now, the module allows {:.2}..={:.2} dBm",
                self.power_dbm, self.min_power_dbm, self.max_power_dbm
            ),
        );
        let detected = match &self.antennas_detected {
            Some(d) if d.is_empty() => ", none detected".to_string(),
            Some(d) => format!(
                ", antenna detected on {}",
                d.iter().map(u8::to_string).collect::<Vec<_>>().join(", ")
            ),
            None => String::new(),
        };
        line(
            "antennas",
            match self.antenna_ports {
                Some(n) => format!("{n} port{}{detected}", if n == 1 { "" } else { "s" }),
                None => format!("not known for this model{detected}"),
            },
        );
        line(
            "phase",
            if self.reports_phase {
                "reported with each read".into()
            } else {
                "not reported (the daemon runs on RSSI alone)".into()
            },
        );
        if self.booted_firmware {
            line(
                "note",
                "it was in its bootloader: the application was booted".into(),
            );
        }
        if self.was_streaming {
            line("note", "it was streaming: the stream was stopped".into());
        }
        s
    }
}

/// Asks the module on `s` what `info` reports.
pub async fn inspect<P: crate::reader::Port>(
    s: &mut Session<'_, P>,
    port: &str,
    baud: u32,
    opts: &DriverOptions,
) -> Result<ModuleInfo, ReaderError> {
    let found = identify(s, baud, opts).await?;
    let t = opts.command_timeout;
    let v = &found.version;
    let serial = match exchange(
        s,
        &Command::Other {
            opcode: 0x10,
            data: vec![0x00, 0x40],
        },
        t,
    )
    .await
    {
        Ok(f) => serial_number(f.frame().data()),
        Err(ReaderError::Device(_)) | Err(ReaderError::Protocol(_)) => None,
        Err(e) => return Err(e),
    };
    let code = RegionReply::parse(exchange(s, &Command::GetRegion, t).await?.frame().data())?.0;
    let region = match code {
        region::NONE => "none".to_string(),
        c => region::name(c).map_or_else(|| format!("0x{c:02X}"), str::to_string),
    };
    let limits = PowerLimits::parse(
        exchange(s, &Command::GetReadPowerLimits, t)
            .await?
            .frame()
            .data(),
    )?;
    let detected = match exchange(s, &Command::antenna_detect(), t).await {
        Ok(f) => AntennaDetection::parse(f.frame().data())
            .ok()
            .map(|d| d.connected_ports().collect()),
        Err(ReaderError::Device(_)) | Err(ReaderError::Protocol(_)) => None,
        Err(e) => return Err(e),
    };
    let dbm = |c: i16| f64::from(c) / 100.0;
    Ok(ModuleInfo {
        port: port.to_string(),
        baud: found.baud,
        model: v.model().name().to_string(),
        hardware: v.hardware_string(),
        firmware: v.firmware_string(),
        firmware_date: v.firmware_date_string(),
        bootloader: v.bootloader_string(),
        serial_number: serial,
        region,
        power_dbm: dbm(limits.set_cdbm),
        min_power_dbm: dbm(limits.min_cdbm),
        max_power_dbm: dbm(limits.max_cdbm),
        antenna_ports: antenna_ports(v.model()),
        antennas_detected: detected,
        reports_phase: v.model().reports_phase(),
        booted_firmware: found.booted_firmware,
        was_streaming: found.was_streaming,
    })
}

/// The serial number in a 0x10 reply: option and flags echoed, a type byte, a length, then
/// ASCII (docs/protocol.md 4.14).
fn serial_number(data: &[u8]) -> Option<String> {
    let (&len, rest) = data.get(3..)?.split_first()?;
    let text = rest.get(..usize::from(len))?;
    let s: String = text
        .iter()
        .filter(|b| b.is_ascii_graphic())
        .map(|&b| char::from(b))
        .collect();
    (!s.is_empty()).then_some(s)
}

impl InfoArgs {
    pub fn run(&self) -> Result<String, ToolError> {
        let cfg = super::load_config(self.config.as_deref(), self.port.as_deref())?;
        let rt = super::runtime()?;
        let info = rt.block_on(async {
            let (path, port) = super::open(&cfg).await?;
            let mut tap = super::tap();
            let mut sink = super::ignore_events;
            let mut s = super::session(port, &mut tap, &mut sink);
            let path = path.display().to_string();
            inspect(&mut s, &path, cfg.serial.baud, &DriverOptions::default())
                .await
                .map_err(|e| ToolError {
                    message: format!("{path}: {e}"),
                    code: EXIT_RUNTIME,
                })
        })?;
        Ok(if self.json {
            format!(
                "{}\n",
                serde_json::to_string(&info).expect("info serialises")
            )
        } else {
            info.text()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_serial_number_of_a_real_reply() {
        // docs/protocol.md 4.14, the HS params log's reply to `FF 02 10 00 40`.
        let data = [
            0x00, 0x40, 0x40, 0x12, 0x34, 0x35, 0x31, 0x36, 0x30, 0x30, 0x36, 0x37, 0x37, 0x30,
            0x31, 0x31, 0x33, 0x30, 0x33, 0x32, 0x34, 0x41,
        ];
        assert_eq!(serial_number(&data).as_deref(), Some("45160067701130324A"));
        assert_eq!(serial_number(&data[..3]), None);
        assert_eq!(serial_number(&data[..10]), None, "shorter than its length");
    }
}
