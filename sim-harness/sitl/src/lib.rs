//! A PX4-style SITL autopilot over MAVLink 2 around the `sim-harness` simulator.
//!
//! # Layers
//! Pure decisions (no I/O): [`mode`] (PX4 custom_mode), [`params`], [`setpoint`]
//! (SET_POSITION_TARGET_LOCAL_NED type_mask rules), [`commander`] (arming, modes, offboard
//! rules, failsafe), [`autopilot`] (MAVLink messages in/out, telemetry), [`tick`] (one
//! control tick). I/O shell: [`camera`] (TCP frames), [`flightlog`], [`runner`] (sockets and
//! pacing). MAVLink framing (the frame scanner, serialisation, named type masks, frames and
//! message ids) is the `mav_frame` crate's, the same code flightd uses. [`sim_backend`] adapts
//! `sim_harness::Sim`; [`vehicle`] uses `sim_harness`'s state and command types, and the
//! [`vehicle::KinematicVehicle`] stands in for the physics in tests.
//!
//! # Logs
//! Through `tracing`, to stderr. `RUST_LOG` filters them (default `info`; e.g.
//! `RUST_LOG=sitl=debug`, `RUST_LOG=warn`). `sitl bench` prints its result, one JSON line, on
//! stdout.
//!
//! # Links (as PX4 SITL)
//! - Offboard API link: sends to UDP 127.0.0.1:14540 (`--offboard-port`) from local port
//!   14580 (`--offboard-local-port`); GCS link: sends to 14550 (`--gcs-port`) from 18570.
//!   Each link answers whoever last sent it a valid MAVLink frame. As PX4 with MAV_x_FORWARD,
//!   messages from other components that are not for this autopilot alone (a companion's
//!   STATUSTEXT and COMMAND_ACK; a ground station's COMMAND_LONG to the companion) are
//!   forwarded to the other link; HEARTBEATs are not ([`autopilot::forwarded`]).
//! - System 1, component 1, MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_PX4, MAVLink 2 out; MAVLink 1
//!   and 2 in (signed MAVLink 2 frames are accepted without checking the signature: this SITL
//!   does not sign). Garbage, bad CRCs, unknown ids and undecodable payloads are dropped and
//!   counted per link (`rx_offboard` / `rx_gcs` in `summary.json`: [`runner::RxStats`]). Streams per link: HEARTBEAT 1 Hz, SYS_STATUS 1, SYSTEM_TIME 1, GPS_RAW_INT 2,
//!   ATTITUDE 50, ATTITUDE_QUATERNION 10, LOCAL_POSITION_NED 30, GLOBAL_POSITION_INT 10,
//!   VFR_HUD 4, POSITION_TARGET_LOCAL_NED 5, HOME_POSITION 0.5, EXTENDED_SYS_STATE 2 (capped
//!   at the 60 Hz control tick); SET_MESSAGE_INTERVAL changes them, REQUEST_MESSAGE sends one.
//! - Commands (COMMAND_LONG or COMMAND_INT, answered with COMMAND_ACK): COMPONENT_ARM_DISARM
//!   (param2 21196 forces a disarm in the air), DO_SET_MODE (param1 = 1, param2 = PX4 main
//!   mode, param3 = sub mode), NAV_TAKEOFF (param7 AMSL or NaN for MIS_TAKEOFF_ALT), NAV_LAND,
//!   NAV_RETURN_TO_LAUNCH, SET_MESSAGE_INTERVAL, REQUEST_MESSAGE,
//!   REQUEST_AUTOPILOT_CAPABILITIES, GET_HOME_POSITION; anything else: UNSUPPORTED. SET_MODE
//!   is honoured too. PARAM_REQUEST_LIST / _READ / PARAM_SET: see [`params`].
//! - Frames: LOCAL_POSITION_NED is the scenario's world NED frame; home is the spawn point;
//!   the world origin is 47.397742 N, 8.545594 E, 488 m AMSL (see [`autopilot`]).
//!
//! # Camera
//! TCP server on 127.0.0.1:5600 (`--camera-port`), 15 Hz of sim time by default; per frame a
//! 32-byte little-endian header (`b"QCAM"`, version 1, pixel format 1 = RGB8, frame id,
//! sim time µs, width, height, payload length) then RGB8 row-major, top row first. See
//! [`camera`].
//!
//! # Lockstep (`--lockstep`)
//! The simulation sits at t = 0 (HEARTBEAT every wall-clock second, frame 0 to each camera
//! client that connects) until the first SET_POSITION_TARGET_LOCAL_NED. From then on it
//! advances one frame period (4 ticks = 1/15 s) each time a SET_POSITION_TARGET_LOCAL_NED has
//! arrived since the last advance, or after `--lockstep-timeout-ms` (100) of wall-clock time
//! without one. After each advance it sends the camera frame and then SYSTEM_TIME
//! (time_boot_ms = sim time) on both links as the "frame done" marker; the SYSTEM_TIME stream
//! is otherwise off in lockstep. A client that sends exactly one setpoint per marker (or per
//! camera frame), and answers within the timeout, gets the same run every time. While armed in
//! AUTO.LAND (or RTL's landing) the autopilot flies itself and no client streams, so lockstep
//! does not wait then: it advances as fast as it can (still handling what arrives) until the
//! vehicle disarms, and the gate closes again.
//!
//! # Outputs (`--out DIR`, at the end, `--duration` or Ctrl-C / SIGTERM)
//! `flight_log.csv` (columns in [`flightlog`]), `summary.json` ([`flightlog::Summary`]), and
//! `trajectory.png` (top-down view of the world with the flown path).

#![deny(missing_docs)]

pub mod autopilot;
pub mod camera;
pub mod commander;
pub mod flightlog;
pub mod mode;
pub mod params;
pub mod runner;
pub mod setpoint;
pub mod sim_backend;
pub mod tick;
pub mod vehicle;
