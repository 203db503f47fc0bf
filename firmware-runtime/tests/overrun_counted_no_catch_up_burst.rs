//! GIVEN the 15 Hz wall-clock loop, WHEN one tick takes longer than two periods, THEN the
//! overrun is counted and the next tick runs on the next slot of the original grid: no burst
//! of back-to-back catch-up ticks (which would send a flurry of stale setpoints and skew the
//! 6-ticks-per-decision timing).

mod common;

use std::time::{Duration, Instant};

use firmware_runtime::control::flight::Controller;
use firmware_runtime::control::ports::{EventBuf, FrameMeta, FramePort};
use common::{IdleInference, PollingLink};
use firmware_runtime::control::tick::{ClockMode, TickIo, Ticker};

struct NoFrames;

impl FramePort for NoFrames {
    fn take_newer(&mut self, deadline: Instant) -> Option<FrameMeta> {
        if let Some(d) = deadline.checked_duration_since(Instant::now()) {
            std::thread::sleep(d);
        }
        None
    }
}

#[test]
fn overrun_counted_no_catch_up_burst() {
    let period = Duration::from_secs_f64(1.0 / 15.0);
    let mut ctl = Controller::new(firmware_runtime::config::Config::default().flight());
    let mut ticker = Ticker::new(ClockMode::Wall, 15.0);
    let (mut link, mut frames, mut inference) = (
        PollingLink {
            polls: 0,
            on_poll: |poll, _: &mut EventBuf| {
                if poll == 10 {
                    std::thread::sleep(Duration::from_millis(170)); // ~2.5 periods
                }
            },
        },
        NoFrames,
        IdleInference,
    );
    let start = Instant::now();
    let mut ends = vec![];
    for _ in 0..20 {
        ticker.tick(&mut ctl, &mut TickIo { link: &mut link, frames: &mut frames, inference: &mut inference });
        ends.push(Instant::now());
    }
    assert_eq!(ticker.overruns, 1, "one overrun counted");
    // After the slow tick (index 9), every tick still starts on the grid, one period apart.
    for w in ends[10..].windows(2) {
        let gap = w[1] - w[0];
        assert!(gap > period.mul_f32(0.7), "catch-up burst: ticks {gap:?} apart");
    }
    // The grid is kept: tick k ends shortly after start + (k + 1 + skipped) periods.
    let total = ends[19] - start;
    let slots = total.as_secs_f64() / period.as_secs_f64();
    assert!((21.5..24.5).contains(&slots), "{slots} periods for 20 ticks with ~2.5 lost to one overrun");
}
