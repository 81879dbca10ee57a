//! Opcodes (docs/protocol.md 3), as plain `u8` constants so frames can carry any byte.

pub const GET_VERSION: u8 = 0x03;
/// Boot firmware (leave the bootloader); the module also sends an unsolicited 0x04 frame with a
/// version payload after every reset (docs/protocol.md 2.4).
pub const BOOT_FIRMWARE: u8 = 0x04;
pub const SET_BAUD_RATE: u8 = 0x06;
pub const BOOT_BOOTLOADER: u8 = 0x09;
pub const GET_CURRENT_PROGRAM: u8 = 0x0C;
pub const HARDWARE_VERSION: u8 = 0x10;
pub const READ_TAG_ID_SINGLE: u8 = 0x21;
/// Read tag multiple (synchronous inventory), and the opcode of every streamed tag frame.
pub const READ_TAG_MULTIPLE: u8 = 0x22;
pub const WRITE_TAG_ID: u8 = 0x23;
pub const WRITE_TAG_DATA: u8 = 0x24;
pub const LOCK_TAG: u8 = 0x25;
pub const KILL_TAG: u8 = 0x26;
pub const READ_TAG_DATA: u8 = 0x28;
pub const GET_TAG_BUFFER: u8 = 0x29;
pub const CLEAR_TAG_BUFFER: u8 = 0x2A;
/// Multi-protocol tag operation: continuous read start/stop and the command wrapper (section 5).
pub const MULTI_PROTOCOL_TAG_OP: u8 = 0x2F;
pub const GET_ANTENNA_PORT: u8 = 0x61;
pub const GET_READ_TX_POWER: u8 = 0x62;
pub const GET_TAG_PROTOCOL: u8 = 0x63;
pub const GET_WRITE_TX_POWER: u8 = 0x64;
pub const GET_FREQUENCY_HOP_TABLE: u8 = 0x65;
pub const GET_GPIO_INPUTS: u8 = 0x66;
pub const GET_REGION: u8 = 0x67;
pub const GET_POWER_MODE: u8 = 0x68;
pub const GET_READER_CONFIG: u8 = 0x6A;
pub const GET_PROTOCOL_PARAM: u8 = 0x6B;
pub const READER_STATS: u8 = 0x6C;
pub const GET_AVAILABLE_PROTOCOLS: u8 = 0x70;
pub const GET_AVAILABLE_REGIONS: u8 = 0x71;
pub const GET_TEMPERATURE: u8 = 0x72;
pub const SET_ANTENNA_PORT: u8 = 0x91;
pub const SET_READ_TX_POWER: u8 = 0x92;
pub const SET_TAG_PROTOCOL: u8 = 0x93;
pub const SET_WRITE_TX_POWER: u8 = 0x94;
pub const SET_FREQUENCY_HOP_TABLE: u8 = 0x95;
pub const SET_GPIO_OUTPUTS: u8 = 0x96;
pub const SET_REGION: u8 = 0x97;
pub const SET_POWER_MODE: u8 = 0x98;
pub const SET_USER_MODE: u8 = 0x99;
pub const SET_READER_CONFIG: u8 = 0x9A;
pub const SET_PROTOCOL_PARAM: u8 = 0x9B;
/// Autonomous-read / user-profile message (unsolicited after a reset in autonomous mode).
pub const AUTONOMOUS_READ: u8 = 0x9D;

/// A short name for logs, `None` for opcodes not in docs/protocol.md 3.
pub fn name(opcode: u8) -> Option<&'static str> {
    Some(match opcode {
        GET_VERSION => "get version",
        BOOT_FIRMWARE => "boot firmware",
        SET_BAUD_RATE => "set baud rate",
        BOOT_BOOTLOADER => "boot bootloader",
        GET_CURRENT_PROGRAM => "get current program",
        HARDWARE_VERSION => "hardware version",
        READ_TAG_ID_SINGLE => "read tag id single",
        READ_TAG_MULTIPLE => "read tag id multiple",
        WRITE_TAG_ID => "write tag id",
        WRITE_TAG_DATA => "write tag data",
        LOCK_TAG => "lock tag",
        KILL_TAG => "kill tag",
        READ_TAG_DATA => "read tag data",
        GET_TAG_BUFFER => "get tag id buffer",
        CLEAR_TAG_BUFFER => "clear tag id buffer",
        MULTI_PROTOCOL_TAG_OP => "multi-protocol tag op",
        GET_ANTENNA_PORT => "get antenna port",
        GET_READ_TX_POWER => "get read tx power",
        GET_TAG_PROTOCOL => "get tag protocol",
        GET_WRITE_TX_POWER => "get write tx power",
        GET_FREQUENCY_HOP_TABLE => "get frequency hop table",
        GET_GPIO_INPUTS => "get gpio inputs",
        GET_REGION => "get region",
        GET_POWER_MODE => "get power mode",
        GET_READER_CONFIG => "get reader config",
        GET_PROTOCOL_PARAM => "get protocol param",
        READER_STATS => "reader stats",
        GET_AVAILABLE_PROTOCOLS => "get available protocols",
        GET_AVAILABLE_REGIONS => "get available regions",
        GET_TEMPERATURE => "get temperature",
        SET_ANTENNA_PORT => "set antenna port",
        SET_READ_TX_POWER => "set read tx power",
        SET_TAG_PROTOCOL => "set tag protocol",
        SET_WRITE_TX_POWER => "set write tx power",
        SET_FREQUENCY_HOP_TABLE => "set frequency hop table",
        SET_GPIO_OUTPUTS => "set gpio outputs",
        SET_REGION => "set region",
        SET_POWER_MODE => "set power mode",
        SET_USER_MODE => "set user mode",
        SET_READER_CONFIG => "set reader config",
        SET_PROTOCOL_PARAM => "set protocol param",
        AUTONOMOUS_READ => "autonomous read",
        _ => return None,
    })
}
