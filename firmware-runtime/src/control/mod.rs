//! Pure decisions: the feature window, policy output -> setpoint, the flight state machine and
//! its failsafes, and the one-tick procedure ([`tick`]) over the I/O traits in [`ports`].
//! Nothing in here opens a socket or a file.

pub mod flight;
pub mod mission;
pub mod ports;
pub mod setpoint;
pub mod tick;
pub mod window;
