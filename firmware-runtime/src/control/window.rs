//! The D3RQN's input window: the last [`WINDOW`] encoder feature vectors, oldest first.

use nav_core::avoid::{FEATURES, WINDOW};

/// One encoder output (Table 2, FC + sigmoid): 256 values in [0, 1], dimensionless.
pub type Features = [f32; FEATURES];

/// The policy input tensor `[1, WINDOW, FEATURES]` as rows, oldest first.
pub type WindowTensor = [Features; WINDOW];

/// Last five feature vectors, oldest first. Fixed capacity: no allocation after start-up.
///
/// A push when full drops the oldest vector (a sliding window, as in training); "full" is not
/// an error here, it is the steady state.
pub struct FeatureWindow(heapless::HistoryBuf<Features, WINDOW>);

impl Default for FeatureWindow {
    fn default() -> Self {
        Self::new()
    }
}

impl FeatureWindow {
    /// An empty window.
    pub const fn new() -> Self {
        Self(heapless::HistoryBuf::new())
    }

    /// Append the newest vector, dropping the oldest once [`WINDOW`] are held.
    pub fn push(&mut self, features: &Features) {
        self.0.write(*features);
    }

    /// Push as in training (`window_fill` in the policy card): the first vector after a
    /// [`Self::clear`] fills the whole window with copies of itself, later ones slide in.
    pub fn push_padded(&mut self, features: &Features) {
        if self.is_empty() {
            for _ in 0..WINDOW {
                self.0.write(*features);
            }
        } else {
            self.0.write(*features);
        }
    }

    /// Number of vectors held, 0..=[`WINDOW`].
    pub fn len(&self) -> usize {
        self.0.len()
    }

    /// True when no vector is held.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// True once [`WINDOW`] vectors are held: only then does the policy see what it was trained on.
    pub fn is_full(&self) -> bool {
        self.0.is_full()
    }

    /// Forget everything (after a heartbeat loss or a new flight).
    pub fn clear(&mut self) {
        self.0.clear();
    }

    /// Copy the window into `out`, oldest first. Returns `false` (and leaves `out` untouched)
    /// while the window is not yet full.
    pub fn copy_oldest_first(&self, out: &mut WindowTensor) -> bool {
        if !self.is_full() {
            return false;
        }
        for (row, features) in out.iter_mut().zip(self.0.oldest_ordered()) {
            row.copy_from_slice(features);
        }
        true
    }
}
