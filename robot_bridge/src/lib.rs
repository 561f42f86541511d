//! The onboard robot bridge for the Raspberry Pi (filled by the robot-bridge issue).
