//! ArduPilot's tables: Rover's custom modes (HEARTBEAT.custom_mode) and
//! their names.

/// ArduPilot Rover's custom modes (HEARTBEAT.custom_mode).
pub mod rover {
    pub const MANUAL: u32 = 0;
    pub const ACRO: u32 = 1;
    pub const STEERING: u32 = 3;
    pub const HOLD: u32 = 4;
    pub const LOITER: u32 = 5;
    pub const FOLLOW: u32 = 6;
    pub const SIMPLE: u32 = 7;
    pub const DOCK: u32 = 8;
    pub const CIRCLE: u32 = 9;
    pub const AUTO: u32 = 10;
    pub const RTL: u32 = 11;
    pub const SMART_RTL: u32 = 12;
    pub const GUIDED: u32 = 15;
    pub const INITIALISING: u32 = 16;

    const NAMES: [(u32, &str); 14] = [
        (MANUAL, "MANUAL"),
        (ACRO, "ACRO"),
        (STEERING, "STEERING"),
        (HOLD, "HOLD"),
        (LOITER, "LOITER"),
        (FOLLOW, "FOLLOW"),
        (SIMPLE, "SIMPLE"),
        (DOCK, "DOCK"),
        (CIRCLE, "CIRCLE"),
        (AUTO, "AUTO"),
        (RTL, "RTL"),
        (SMART_RTL, "SMART_RTL"),
        (GUIDED, "GUIDED"),
        (INITIALISING, "INITIALISING"),
    ];

    /// The mode's name, or `None` for a number Rover does not define.
    pub fn name(mode: u32) -> Option<&'static str> {
        NAMES.iter().find(|(m, _)| *m == mode).map(|(_, n)| *n)
    }

    /// The mode number of a name (case-insensitive).
    pub fn from_name(name: &str) -> Option<u32> {
        NAMES
            .iter()
            .find(|(_, n)| n.eq_ignore_ascii_case(name))
            .map(|(m, _)| *m)
    }
}
