//! `flightd`, the companion-computer flight runtime of the paper's obstacle-avoidance stack.
//!
//! Camera frame (320x240 RGB8) -> encoder (Table 2, 1x3x240x320 in [0, 1] -> 1x256
//! sigmoid features) -> window of the last 5 feature vectors, oldest first -> avoidance D3RQN
//! (Table 3) -> 5 Q-values -> argmax -> Table 4 action (`nav_core::avoid::AVOID_ACTIONS`,
//! 2 m/s forward, yaw rate in FRD) -> MAVLink SET_POSITION_TARGET_LOCAL_NED (velocity + yaw
//! rate, type_mask 1479, MAV_FRAME_BODY_NED by default) over UDP or serial, plus a 1 Hz
//! HEARTBEAT (MAV_TYPE_ONBOARD_CONTROLLER).
//!
//! # Decision timing
//! The policy was trained with one decision per 0.4 s (`nav_core::avoid::DECISION_INTERVAL_S`)
//! and a window of 5 decisions. The loop runs at 15 Hz, so **every 6th tick of the avoid phase
//! is a decision tick**: the current frame is encoded, its features are pushed into the window
//! (so consecutive window entries are 0.4 s apart, as in training) and, once the window holds 5,
//! the policy picks an action. The action is held for the next 6 ticks and its setpoint is
//! re-sent on every tick (15 Hz, well above PX4's 2 Hz offboard minimum). Other loop rates are
//! accepted only if rate x 0.4 s is a whole number of ticks. As in training (`window_fill` in
//! the policy card), the first feature vector of the avoid phase fills the whole window with
//! copies of itself, so the first decision is taken on the first decision tick; until then
//! (and until the first result is back) the vehicle hovers. The model cards are checked for
//! `decision_interval_s == 0.4` and `window == 5` at start-up, and the ONNX file against the
//! card's `onnx.sha256` when present.
//!
//! # Crate map (what may depend on what)
//! - [`control`]: pure decisions — feature window, policy output -> setpoint, flight state
//!   machine and failsafes, and [`control::tick`], *what happens in one tick*, written against
//!   the traits in [`control::ports`]. No sockets, files or threads. Depends on `nav_core` only.
//! - [`inference`]: the [`inference::backend::Backend`] trait (the inference boundary), two
//!   backends: the arena (`inference::arena`, the default: tract's optimised graph compiled
//!   onto one pre-planned arena, no allocation per run) and tract's own plan; both with our
//!   AVX2 direct and Winograd convolutions; model-card checks, reference verification, and the
//!   inference thread.
//! - [`link`]: MAVLink in/out over UDP or serial, optional signing; framing is `mav_frame`'s
//!   (shared with `sitl`); STATUSTEXT and COMMAND_ACK for the ground station.
//! - [`camera`]: frame sources (SITL TCP stream, PNG replay, V4L2 with `--features v4l2`) and
//!   the frame-slot pool.
//! - [`plan`]: `flightd plan`, the global planner on a known map (configured backend, nav-core
//!   A* check).
//! - [`mission`]: `flightd fly --mission FILE`: the mission file checked on its known map, the
//!   initial plan and the re-plans; the navigator itself flies in [`control::mission`].
//! - [`config`], [`paths`], [`runtime`], [`telemetry`], [`check`], [`watchdog`]: configuration
//!   and its installed paths, assembly, latency histograms, `flightd check`, systemd's watchdog.
//!
//! # Logs
//! Logs go to stderr through `tracing`; `RUST_LOG` filters them (default `info`; for example
//! `RUST_LOG=firmware_runtime=debug`).
//!
//! # Threads and allocation
//! The control thread allocates nothing per tick: frames live in four pre-allocated slots
//! ([`camera::pool::FramePool`]); the inference thread (on the arena backend it allocates
//! nothing per run, `tests/zero_alloc_arena_runs.rs`; on tract about 5 times per encoder run
//! and 160 per policy run; `flightd bench` counts them) is given a slot index or a copy of the window through one job slot and
//! returns results through one result slot (mutex + condvar, no channel); MAVLink frames are
//! serialised into a stack `MAVLinkV2MessageRaw`. `tests/zero_alloc_control_tick.rs` checks it.
//! With `--mission`, a fourth thread runs the re-plans ([`mission::ReplanWorker`], one slot,
//! mutex + condvar); a re-plan allocates on it, the control thread's ticks still do not.
#![deny(missing_docs)]

pub mod alloc_count;
pub mod camera;
pub mod check;
pub mod config;
pub mod control;
pub mod inference;
pub mod link;
pub mod mission;
pub mod paths;
pub mod plan;
pub mod runtime;
pub mod telemetry;
pub mod watchdog;
