//! Pre-allocated frame slots shared by the camera thread, the control thread and the inference
//! thread. Hand-off is by slot index under one mutex + condvar: nothing is allocated per frame.

use std::sync::{Condvar, Mutex, MutexGuard};
use std::time::Instant;

use crate::control::ports::{FrameMeta, FramePort};

/// Bytes of one RGB8 frame at the encoder's resolution (320 x 240 x 3).
pub const FRAME_BYTES: usize = nav_core::avoid::IMAGE_WIDTH * nav_core::avoid::IMAGE_HEIGHT * 3;

/// Slots: one being written, one latest, one held by control, one lent to inference.
pub const SLOTS: usize = 4;

#[derive(Debug, Clone, Copy, Default)]
struct Slot {
    writing: bool,
    latest: bool,
    control: bool,
    inference: bool,
    frame_id: u64,
    sim_time_us: u64,
    received: Option<Instant>,
}

impl Slot {
    fn free(&self) -> bool {
        !(self.writing || self.latest || self.control || self.inference)
    }
}

#[derive(Debug, Default)]
struct State {
    slots: [Slot; SLOTS],
    latest: Option<usize>,
    closed: bool,
}

/// The frame slots and their ownership flags.
pub struct FramePool {
    state: Mutex<State>,
    changed: Condvar,
    pixels: [Mutex<Vec<u8>>; SLOTS],
}

impl Default for FramePool {
    fn default() -> Self {
        Self::new()
    }
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

impl FramePool {
    /// Allocate all slots (the only allocation of the frame path).
    pub fn new() -> Self {
        Self {
            state: Mutex::new(State::default()),
            changed: Condvar::new(),
            pixels: std::array::from_fn(|_| Mutex::new(vec![0u8; FRAME_BYTES])),
        }
    }

    /// Camera side: reserve a free slot to write into; `None` if every slot is in use.
    pub fn begin_write(&self) -> Option<usize> {
        let mut st = lock(&self.state);
        let index = st.slots.iter().position(Slot::free)?;
        st.slots[index].writing = true;
        Some(index)
    }

    /// RGB8 pixels of `slot`, row-major, top row first, [`FRAME_BYTES`] long.
    pub fn pixels(&self, slot: usize) -> MutexGuard<'_, Vec<u8>> {
        lock(&self.pixels[slot.min(SLOTS - 1)])
    }

    /// Camera side: `slot` is complete; it becomes the latest frame (the previous latest is freed).
    pub fn publish(&self, slot: usize, frame_id: u64, sim_time_us: u64) {
        let mut st = lock(&self.state);
        if let Some(prev) = st.latest.take() {
            st.slots[prev].latest = false;
        }
        let s = &mut st.slots[slot];
        s.writing = false;
        s.latest = true;
        s.frame_id = frame_id;
        s.sim_time_us = sim_time_us;
        s.received = Some(Instant::now());
        st.latest = Some(slot);
        drop(st);
        self.changed.notify_all();
    }

    /// Camera side: give a slot back without publishing (read error).
    pub fn abort_write(&self, slot: usize) {
        lock(&self.state).slots[slot].writing = false;
    }

    /// Wake every waiter and make further waits return at once (shutdown).
    pub fn close(&self) {
        lock(&self.state).closed = true;
        self.changed.notify_all();
    }

    /// Control side: wait for a latest frame with an id other than `last_id`, take it and free
    /// the previously held one (unless inference still reads it).
    pub fn take_newer(&self, last_id: Option<u64>, deadline: Instant) -> Option<FrameMeta> {
        let mut st = lock(&self.state);
        loop {
            if let Some(index) = st.latest {
                let slot = st.slots[index];
                if Some(slot.frame_id) != last_id {
                    for s in st.slots.iter_mut() {
                        s.control = false;
                    }
                    st.slots[index].control = true;
                    return Some(FrameMeta {
                        slot: index,
                        frame_id: slot.frame_id,
                        sim_time_us: slot.sim_time_us,
                        received: slot.received.unwrap_or_else(Instant::now),
                    });
                }
            }
            let now = Instant::now();
            if st.closed || now >= deadline {
                return None;
            }
            st = self.changed.wait_timeout(st, deadline - now).unwrap_or_else(|p| p.into_inner()).0;
        }
    }

    /// Control side: `slot` is handed to the inference thread, which must [`Self::release_inference`] it.
    pub fn lend_to_inference(&self, slot: usize) {
        lock(&self.state).slots[slot.min(SLOTS - 1)].inference = true;
    }

    /// Inference side: done reading `slot`.
    pub fn release_inference(&self, slot: usize) {
        lock(&self.state).slots[slot.min(SLOTS - 1)].inference = false;
    }
}

/// The control thread's end of a [`FramePool`].
pub struct PoolReader {
    pool: std::sync::Arc<FramePool>,
    last_id: Option<u64>,
}

impl PoolReader {
    /// Read frames from `pool`.
    pub fn new(pool: std::sync::Arc<FramePool>) -> Self {
        Self { pool, last_id: None }
    }
}

impl FramePort for PoolReader {
    fn take_newer(&mut self, deadline: Instant) -> Option<FrameMeta> {
        let frame = self.pool.take_newer(self.last_id, deadline)?;
        self.last_id = Some(frame.frame_id);
        Some(frame)
    }
}
