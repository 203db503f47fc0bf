//! Many `QuadAvoid-v0` episodes stepped together on perfect perception: the batched,
//! render-free environment of the avoidance pipeline's reinforcement learning.
//!
//! Each slot is an [`AvoidEnv`]; a batch step holds every slot's action for one decision
//! (physics and controller exactly as [`AvoidEnv::step`]), then renders only the horizon band's
//! depth into the slot's [`AvoidEnv::depth_scan`]: no RGB frame. The slots are split over
//! `threads` scoped OS threads per call, so one Python call keeps both cores busy. Buffers are
//! allocated when the batch is built; stepping allocates nothing.
//!
//! Slots do not reset themselves: a slot whose episode ended (terminated or truncated) keeps its
//! last state until [`AvoidBatch::reset`] gives it a new seed, and stepping it before that is
//! [`BatchError::Finished`].

use crate::avoid_env::{AvoidConfig, AvoidEnv, AvoidStep, EnvError, SCAN_BINS};
use crate::avoid_expert::ExpertConfig;
use nav_core::avoid::AVOID_ACTIONS_N;

/// Most slots in one batch.
pub const MAX_SLOTS: usize = 4096;

/// Errors of a batch call; each names the slot it concerns.
#[derive(Debug, thiserror::Error)]
pub enum BatchError {
    /// A batch of no slots, or more than [`MAX_SLOTS`].
    #[error("a batch of {0} slots: choose 1..={MAX_SLOTS}")]
    Size(usize),
    /// An argument whose length is not the batch's (or the reset's index list's).
    #[error("{what} has {got} entries; expected {want}")]
    Length {
        /// Which argument.
        what: &'static str,
        /// Its length.
        got: usize,
        /// The length it must have.
        want: usize,
    },
    /// A slot index outside the batch.
    #[error("slot {0} is outside the batch of {1}")]
    Slot(usize, usize),
    /// A slot stepped after its episode ended, before a reset gave it a new seed.
    #[error("slot {0}: its episode has ended (collision or success); reset it with a new seed first")]
    Finished(usize),
    /// A slot's environment refused the call.
    #[error("slot {slot}: {source}")]
    Env {
        /// The slot.
        slot: usize,
        /// What its environment said.
        source: EnvError,
    },
}

/// What one batch step produced, per slot (the slot's index is the position).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SlotStep {
    /// Eq. 9 reward.
    pub reward: f32,
    /// Collided: the episode ended in failure.
    pub terminated: bool,
    /// Reached the success count: the episode ended in success.
    pub truncated: bool,
    /// Closest approach to an obstacle surface during the step, m.
    pub min_obstacle_m: f32,
    /// Decisions the slot's episode has taken.
    pub decisions: u32,
}

impl From<AvoidStep> for SlotStep {
    fn from(s: AvoidStep) -> Self {
        SlotStep { reward: s.reward, terminated: s.terminated, truncated: s.truncated, min_obstacle_m: s.min_obstacle_m, decisions: s.decisions }
    }
}

struct Slot {
    env: AvoidEnv,
    live: bool,
}

/// `n` avoidance episodes stepped together (see the module docs).
pub struct AvoidBatch {
    slots: Vec<Slot>,
    /// Per slot, its current depth scan ([`SCAN_BINS`] values in [0, 1]), slot-major.
    scans: Vec<f32>,
    steps: Vec<SlotStep>,
    threads: usize,
}

/// Runs `f(slot index, slot, its scan row, its step)` over every slot, the slots split into
/// `threads` contiguous chunks, each on a scoped thread (the caller's thread takes the first).
fn par_slots<F>(slots: &mut [Slot], scans: &mut [f32], steps: &mut [SlotStep], threads: usize, f: F) -> Result<(), BatchError>
where
    F: Fn(usize, &mut Slot, &mut [f32], &mut SlotStep) -> Result<(), BatchError> + Sync,
{
    let n = slots.len();
    let per = n.div_ceil(threads.clamp(1, n.max(1)));
    let run = |base: usize, sl: &mut [Slot], sc: &mut [f32], st: &mut [SlotStep]| -> Result<(), BatchError> {
        for (k, ((slot, scan), step)) in sl.iter_mut().zip(sc.chunks_exact_mut(SCAN_BINS)).zip(st.iter_mut()).enumerate() {
            f(base + k, slot, scan, step)?;
        }
        Ok(())
    };
    if per >= n {
        return run(0, slots, scans, steps);
    }
    std::thread::scope(|scope| {
        let mut handles = Vec::new();
        let mut first = None;
        for (c, ((sl, sc), st)) in slots.chunks_mut(per).zip(scans.chunks_mut(per * SCAN_BINS)).zip(steps.chunks_mut(per)).enumerate() {
            if c == 0 {
                first = Some((sl, sc, st));
            } else {
                let run = &run;
                handles.push(scope.spawn(move || run(c * per, sl, sc, st)));
            }
        }
        let mut out = match first {
            Some((sl, sc, st)) => run(0, sl, sc, st),
            None => Ok(()),
        };
        for h in handles {
            let r = h.join().unwrap_or_else(|p| std::panic::resume_unwind(p));
            if out.is_ok() {
                out = r;
            }
        }
        out
    })
}

impl AvoidBatch {
    /// `n` slots of environments with settings `cfg`, stepped over `threads` threads (0: the
    /// machine's available parallelism); no slot has an episode until [`Self::reset`].
    pub fn new(n: usize, cfg: AvoidConfig, threads: usize) -> Result<AvoidBatch, BatchError> {
        if n == 0 || n > MAX_SLOTS {
            return Err(BatchError::Size(n));
        }
        let threads = if threads == 0 { std::thread::available_parallelism().map_or(1, |p| p.get()) } else { threads };
        Ok(AvoidBatch {
            slots: (0..n).map(|_| Slot { env: AvoidEnv::new(cfg), live: false }).collect(),
            scans: vec![0.0; n * SCAN_BINS],
            steps: vec![SlotStep::default(); n],
            threads: threads.min(n),
        })
    }

    /// Slots in the batch.
    pub fn len(&self) -> usize {
        self.slots.len()
    }

    /// Whether the batch has no slots (never: a batch has at least one).
    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }

    /// Threads a call splits the slots over.
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// Starts the episode of `seeds[k]` in slot `slots[k]` (every slot in order when `slots` is
    /// None, then `seeds` has one seed per slot) and scans its first view.
    pub fn reset(&mut self, seeds: &[u64], slots: Option<&[usize]>) -> Result<(), BatchError> {
        let n = self.slots.len();
        let idx: Vec<usize> = match slots {
            Some(s) => s.to_vec(),
            None => (0..n).collect(),
        };
        if seeds.len() != idx.len() {
            return Err(BatchError::Length { what: "seeds", got: seeds.len(), want: idx.len() });
        }
        let mut seed_of = vec![None; n];
        for (&i, &s) in idx.iter().zip(seeds) {
            if i >= n {
                return Err(BatchError::Slot(i, n));
            }
            seed_of[i] = Some(s);
        }
        par_slots(&mut self.slots, &mut self.scans, &mut self.steps, self.threads, |i, slot, scan, step| {
            let Some(seed) = seed_of[i] else { return Ok(()) };
            slot.env.reset_blind(seed).map_err(|source| BatchError::Env { slot: i, source })?;
            slot.env.depth_scan(scan).map_err(|source| BatchError::Env { slot: i, source })?;
            slot.live = true;
            *step = SlotStep::default();
            Ok(())
        })
    }

    /// Holds `actions[k]` (Table 4 indices) in slot `k` for one decision, every slot; then each
    /// slot's new depth scan is in [`Self::scans`] and what the step produced in
    /// [`Self::steps`]. Every slot must have a running episode.
    pub fn step(&mut self, actions: &[usize]) -> Result<(), BatchError> {
        let n = self.slots.len();
        if actions.len() != n {
            return Err(BatchError::Length { what: "actions", got: actions.len(), want: n });
        }
        if let Some(i) = self.slots.iter().position(|s| !s.live) {
            return Err(BatchError::Finished(i));
        }
        if let Some(i) = actions.iter().position(|&a| a >= AVOID_ACTIONS_N) {
            return Err(BatchError::Env { slot: i, source: EnvError::BadAction(actions[i], AVOID_ACTIONS_N) });
        }
        par_slots(&mut self.slots, &mut self.scans, &mut self.steps, self.threads, |i, slot, scan, step| {
            let s = slot.env.step_scan(actions[i], scan).map_err(|source| BatchError::Env { slot: i, source })?;
            slot.live = !(s.terminated || s.truncated);
            *step = s.into();
            Ok(())
        })
    }

    /// Every slot's current depth scan, slot-major: `len() * SCAN_BINS` values in [0, 1].
    pub fn scans(&self) -> &[f32] {
        &self.scans
    }

    /// What the last step produced in each slot (zeros for a slot reset since).
    pub fn steps(&self) -> &[SlotStep] {
        &self.steps
    }

    /// The expert `cfg`'s value of each Table 4 action in every slot's current state
    /// ([`ExpertConfig::action_values`]), into `out` (`len() * AVOID_ACTIONS_N`, slot-major);
    /// `seen_frames` as `AvoidEnv::visible_scenario` (None: every obstacle, privileged). Computed
    /// over the batch's threads. A slot without a running episode is an error naming it.
    pub fn expert_values(&mut self, cfg: &ExpertConfig, seen_frames: Option<u32>, out: &mut [f32]) -> Result<(), BatchError> {
        let n = self.slots.len();
        if out.len() != n * AVOID_ACTIONS_N {
            return Err(BatchError::Length { what: "out", got: out.len(), want: n * AVOID_ACTIONS_N });
        }
        let threads = self.threads;
        let per = n.div_ceil(threads.max(1));
        let slots = &self.slots;
        let value = |i: usize, slot: &Slot, o: &mut [f32]| -> Result<(), BatchError> {
            let sim = slot.env.sim().filter(|_| slot.live).ok_or(BatchError::Finished(i))?;
            let v = match seen_frames {
                None => cfg.action_values(sim.scenario(), &sim.state()),
                Some(k) => {
                    let sc = slot.env.visible_scenario(k.max(1)).ok_or(BatchError::Finished(i))?;
                    cfg.action_values(&sc, &sim.state())
                }
            };
            o.copy_from_slice(&v);
            Ok(())
        };
        std::thread::scope(|scope| {
            let mut handles = Vec::new();
            for (c, (sl, o)) in slots.chunks(per).zip(out.chunks_mut(per * AVOID_ACTIONS_N)).enumerate() {
                let value = &value;
                handles.push(scope.spawn(move || -> Result<(), BatchError> {
                    for (k, (slot, oo)) in sl.iter().zip(o.chunks_exact_mut(AVOID_ACTIONS_N)).enumerate() {
                        value(c * per + k, slot, oo)?;
                    }
                    Ok(())
                }));
            }
            handles.into_iter().map(|h| h.join().unwrap_or_else(|p| std::panic::resume_unwind(p))).collect::<Result<Vec<()>, _>>().map(|_| ())
        })
    }

    /// Slot `i`'s environment (its simulator, scenario and sighting record), if `i` is in the batch.
    pub fn env(&self, i: usize) -> Option<&AvoidEnv> {
        self.slots.get(i).map(|s| &s.env)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> AvoidConfig {
        AvoidConfig { family: None, ..AvoidConfig::default() }
    }

    #[test]
    fn batch_step_matches_one_env_stepped_alone_slot_for_slot() {
        let seeds = [500_000u64, 500_001, 500_002];
        let actions = [[0usize, 1, 2], [3, 4, 0], [2, 2, 1], [1, 0, 4]];
        let mut batch = AvoidBatch::new(3, cfg(), 2).unwrap();
        batch.reset(&seeds, None).unwrap();
        let mut singles: Vec<AvoidEnv> = seeds.iter().map(|&s| {
            let mut e = AvoidEnv::new(cfg());
            e.reset(s).unwrap();
            e
        }).collect();
        let mut scan = [0f32; SCAN_BINS];
        for (k, e) in singles.iter_mut().enumerate() {
            e.depth_scan(&mut scan).unwrap();
            assert_eq!(&batch.scans()[k * SCAN_BINS..(k + 1) * SCAN_BINS], &scan[..]);
        }
        for acts in actions {
            batch.step(&acts).unwrap();
            for (k, e) in singles.iter_mut().enumerate() {
                let s = e.step(acts[k]).unwrap();
                e.depth_scan(&mut scan).unwrap();
                assert_eq!(batch.steps()[k], SlotStep::from(s), "slot {k}");
                assert_eq!(&batch.scans()[k * SCAN_BINS..(k + 1) * SCAN_BINS], &scan[..], "slot {k}");
            }
        }
    }

    #[test]
    fn depth_scan_is_the_band_minimum_of_the_full_depth_image() {
        let mut e = AvoidEnv::new(cfg());
        e.reset(900_101).unwrap();
        for a in [0usize, 0, 1, 0] {
            e.step(a).unwrap();
        }
        let (w, h) = (320usize, 240usize);
        let mut depth = vec![0f32; w * h];
        e.render_depth(&mut depth).unwrap();
        let mut want = [0f32; SCAN_BINS];
        for (b, o) in want.iter_mut().enumerate() {
            let mut m = f32::INFINITY;
            for r in crate::avoid_env::SCAN_BAND_ROWS.0..crate::avoid_env::SCAN_BAND_ROWS.1 {
                for c in b * 10..(b + 1) * 10 {
                    m = m.min(depth[r * w + c]);
                }
            }
            *o = m.min(crate::avoid_env::SCAN_CAP_M) / crate::avoid_env::SCAN_CAP_M;
        }
        let mut got = [0f32; SCAN_BINS];
        e.depth_scan(&mut got).unwrap();
        assert_eq!(got, want);
        assert!(got.iter().any(|&v| v < 1.0), "the view should show an obstacle within the cap");
    }

    #[test]
    fn ended_slot_must_be_reset_before_it_steps_again() {
        let mut batch = AvoidBatch::new(1, AvoidConfig { success_decisions: 2, ..cfg() }, 1).unwrap();
        batch.reset(&[500_010], None).unwrap();
        batch.step(&[0]).unwrap();
        batch.step(&[0]).unwrap();
        assert!(batch.steps()[0].terminated || batch.steps()[0].truncated);
        let e = batch.step(&[0]).unwrap_err();
        assert!(matches!(e, BatchError::Finished(0)), "{e}");
        assert!(e.to_string().contains("reset it"), "{e}");
        batch.reset(&[500_011], Some(&[0])).unwrap();
        batch.step(&[0]).unwrap();
    }

    #[test]
    fn bad_batch_arguments_are_errors_naming_the_argument() {
        assert!(matches!(AvoidBatch::new(0, cfg(), 1), Err(BatchError::Size(0))));
        let mut batch = AvoidBatch::new(2, cfg(), 2).unwrap();
        let e = batch.reset(&[1], None).unwrap_err();
        assert!(e.to_string().contains("seeds has 1 entries; expected 2"), "{e}");
        let e = batch.reset(&[1], Some(&[5])).unwrap_err();
        assert!(matches!(e, BatchError::Slot(5, 2)), "{e}");
        batch.reset(&[1, 2], None).unwrap();
        let e = batch.step(&[0, 7]).unwrap_err();
        assert!(e.to_string().contains("slot 1"), "{e}");
        let mut out = vec![0f32; 3];
        assert!(batch.expert_values(&ExpertConfig::default(), Some(1), &mut out).is_err());
    }

    #[test]
    fn batch_expert_values_match_the_single_env_expert() {
        let mut batch = AvoidBatch::new(3, cfg(), 2).unwrap();
        batch.reset(&[500_020, 500_021, 500_022], None).unwrap();
        batch.step(&[0, 1, 2]).unwrap();
        let ec = ExpertConfig::default();
        let mut out = vec![0f32; 3 * AVOID_ACTIONS_N];
        batch.expert_values(&ec, Some(1), &mut out).unwrap();
        for k in 0..3 {
            let env = batch.env(k).unwrap();
            let sc = env.visible_scenario(1).unwrap();
            let want = ec.action_values(&sc, &env.sim().unwrap().state());
            assert_eq!(&out[k * AVOID_ACTIONS_N..(k + 1) * AVOID_ACTIONS_N], &want[..]);
        }
    }
}
