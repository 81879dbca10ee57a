//! `m6e-track ports`: the serial ports the system has (through the `serialport` crate), USB
//! ones first with their vendor and product ids, manufacturer, product and serial number, and
//! the stable `/dev/serial/by-id/` names udev gives them. The built-in UARTs (`ttyS*`) are
//! many and rarely a reader: listed only with `--all`.

use std::path::{Path, PathBuf};

use clap::Args;
use serde::Serialize;
use serialport::SerialPortType;

/// Lists the serial ports, USB first, to find which one is the reader.
#[derive(Debug, Clone, Args)]
pub struct PortsArgs {
    /// Also list the built-in serial ports (ttyS*).
    #[arg(long)]
    pub all: bool,

    /// One JSON array of objects instead of one line per port.
    #[arg(long)]
    pub json: bool,
}

/// One port.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PortEntry {
    pub path: String,
    /// "usb", "pci", "bluetooth" or "unknown".
    pub kind: &'static str,
    /// USB vendor and product id, 4 hex digits each.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub vid: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pid: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub manufacturer: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub product: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub serial_number: Option<String>,
    /// Names under /dev/serial/by-id that point at it (stable across replugs: use one as
    /// `[serial] port`).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub by_id: Vec<String>,
}

impl PortEntry {
    /// One line: the path, then what is known.
    pub fn line(&self) -> String {
        let mut s = format!("{:<16} {}", self.path, self.kind);
        if let (Some(v), Some(p)) = (&self.vid, &self.pid) {
            s.push_str(&format!(" {v}:{p}"));
        }
        for (label, v) in [
            ("manufacturer", &self.manufacturer),
            ("product", &self.product),
            ("serial", &self.serial_number),
        ] {
            if let Some(v) = v {
                s.push_str(&format!("  {label} \"{v}\""));
            }
        }
        for b in &self.by_id {
            s.push_str(&format!("  {b}"));
        }
        s
    }
}

/// The ports, USB first, then by path; `ttyS*` only with `all`.
pub fn list(all: bool) -> Result<Vec<PortEntry>, String> {
    let ports = serialport::available_ports().map_err(|e| e.to_string())?;
    let by_id = by_id_links(Path::new("/dev/serial/by-id"));
    let mut v: Vec<PortEntry> = ports
        .into_iter()
        .filter(|p| all || !is_builtin_uart(&p.port_name))
        .map(|p| {
            let target = std::fs::canonicalize(&p.port_name).ok();
            let links = by_id
                .iter()
                .filter(|(_, t)| Some(t) == target.as_ref())
                .map(|(l, _)| l.display().to_string())
                .collect();
            let mut e = PortEntry {
                path: p.port_name,
                kind: "unknown",
                vid: None,
                pid: None,
                manufacturer: None,
                product: None,
                serial_number: None,
                by_id: links,
            };
            match p.port_type {
                SerialPortType::UsbPort(u) => {
                    e.kind = "usb";
                    e.vid = Some(format!("{:04x}", u.vid));
                    e.pid = Some(format!("{:04x}", u.pid));
                    e.manufacturer = u.manufacturer;
                    e.product = u.product;
                    e.serial_number = u.serial_number;
                }
                SerialPortType::PciPort => e.kind = "pci",
                SerialPortType::BluetoothPort => e.kind = "bluetooth",
                SerialPortType::Unknown => {}
            }
            e
        })
        .collect();
    v.sort_by(|a, b| (a.kind != "usb", &a.path).cmp(&(b.kind != "usb", &b.path)));
    Ok(v)
}

/// A built-in UART: `/dev/ttyS<n>` (a PC has 4 to 32 of them, nearly always unused).
fn is_builtin_uart(path: &str) -> bool {
    path.strip_prefix("/dev/ttyS")
        .is_some_and(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()))
}

/// The symlinks in `dir` and the devices they resolve to.
fn by_id_links(dir: &Path) -> Vec<(PathBuf, PathBuf)> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut v: Vec<(PathBuf, PathBuf)> = entries
        .flatten()
        .filter_map(|e| {
            let p = e.path();
            std::fs::canonicalize(&p).ok().map(|t| (p, t))
        })
        .collect();
    v.sort();
    v
}

impl PortsArgs {
    pub fn run(&self) -> u8 {
        let ports = match list(self.all) {
            Ok(p) => p,
            Err(e) => {
                crate::say!("m6e-track ports: cannot list the serial ports: {e}");
                return super::EXIT_RUNTIME;
            }
        };
        if self.json {
            println!(
                "{}",
                serde_json::to_string(&ports).expect("ports serialise")
            );
        } else {
            for p in &ports {
                println!("{}", p.line());
            }
        }
        if ports.is_empty() {
            crate::say!(
                "m6e-track ports: no serial ports found{} (a USB reader shows up as \
                 /dev/ttyUSB* or /dev/ttyACM* once plugged in)",
                if self.all {
                    ""
                } else {
                    " besides the built-in ttyS* (--all lists them)"
                }
            );
        }
        0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_ttys_n_is_a_builtin_uart() {
        assert!(is_builtin_uart("/dev/ttyS0"));
        assert!(is_builtin_uart("/dev/ttyS31"));
        assert!(!is_builtin_uart("/dev/ttyUSB0"));
        assert!(!is_builtin_uart("/dev/ttyS"));
        assert!(!is_builtin_uart("/dev/ttySAC0"));
    }

    #[test]
    fn a_usb_line_names_everything_known() {
        let e = PortEntry {
            path: "/dev/ttyUSB0".into(),
            kind: "usb",
            vid: Some("0403".into()),
            pid: Some("6001".into()),
            manufacturer: Some("FTDI".into()),
            product: Some("FT232R USB UART".into()),
            serial_number: Some("A10K5ZXY".into()),
            by_id: vec!["/dev/serial/by-id/usb-FTDI_FT232R_USB_UART_A10K5ZXY-if00-port0".into()],
        };
        assert_eq!(
            e.line(),
            "/dev/ttyUSB0     usb 0403:6001  manufacturer \"FTDI\"  product \"FT232R USB UART\"  \
             serial \"A10K5ZXY\"  /dev/serial/by-id/usb-FTDI_FT232R_USB_UART_A10K5ZXY-if00-port0"
        );
    }
}
