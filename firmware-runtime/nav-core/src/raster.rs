//! Known-obstacle map rasteriser and the planner's 3x120x160 observation (paper, 3.2.2).
//!
//! Map pixels: row 0 is the north edge, column 0 the west edge; a pixel is `m_per_px` metres
//! square. The grid is allocated once when the map is made; rasterising and encoding write into
//! existing buffers.

use crate::geometry::Footprint;

/// Map height, px (rows, north to south).
pub const MAP_H: usize = 120;
/// Map width, px (columns, west to east).
pub const MAP_W: usize = 160;
/// Channels of the planner observation: obstacles, goal, current position.
pub const MAP_C: usize = 3;
/// Radius of the goal and position marks in channels 1 and 2, px.
pub const MARK_RADIUS_PX: f32 = 2.0;

/// How local NED metres map onto map pixels.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MapFrame {
    /// North coordinate of the map's top edge, m (local NED).
    pub north_max_m: f32,
    /// East coordinate of the map's left edge, m (local NED).
    pub east_min_m: f32,
    /// Edge length of one pixel, m.
    pub m_per_px: f32,
}

impl MapFrame {
    /// A frame of `MAP_W` x `MAP_H` px centred on (north, east) with the given resolution.
    pub fn centred(north_m: f32, east_m: f32, m_per_px: f32) -> Self {
        MapFrame {
            north_max_m: north_m + 0.5 * MAP_H as f32 * m_per_px,
            east_min_m: east_m - 0.5 * MAP_W as f32 * m_per_px,
            m_per_px,
        }
    }

    /// Local NED (north, east) in m -> (row, col) in px, continuous.
    pub fn to_px(&self, north_m: f32, east_m: f32) -> (f32, f32) {
        ((self.north_max_m - north_m) / self.m_per_px, (east_m - self.east_min_m) / self.m_per_px)
    }

    /// (row, col) in px -> local NED (north, east) in m.
    pub fn to_m(&self, row: f32, col: f32) -> (f32, f32) {
        (self.north_max_m - row * self.m_per_px, self.east_min_m + col * self.m_per_px)
    }
}

/// Occupancy of the known obstacles, one byte per pixel (1 = occupied), row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct GridMap {
    cells: Vec<u8>,
}

impl Default for GridMap {
    fn default() -> Self {
        Self::new()
    }
}

impl GridMap {
    /// An empty map (allocates its `MAP_H * MAP_W` cells once).
    pub fn new() -> Self {
        GridMap { cells: vec![0; MAP_H * MAP_W] }
    }

    /// A map from `MAP_H * MAP_W` row-major cells (non-zero = occupied); `None` on a wrong length.
    pub fn from_cells(cells: &[u8]) -> Option<Self> {
        (cells.len() == MAP_H * MAP_W).then(|| GridMap { cells: cells.iter().map(|&c| (c != 0) as u8).collect() })
    }

    /// Clears every cell.
    pub fn clear(&mut self) {
        self.cells.fill(0);
    }

    /// Cells, row-major, 1 = occupied.
    pub fn cells(&self) -> &[u8] {
        &self.cells
    }

    /// Whether pixel (row, col) is occupied; outside the map counts as occupied.
    pub fn occupied(&self, row: i32, col: i32) -> bool {
        if row < 0 || col < 0 || row >= MAP_H as i32 || col >= MAP_W as i32 {
            return true;
        }
        self.cells[row as usize * MAP_W + col as usize] != 0
    }

    /// Whether continuous position (row, col) px is free (inside the map, cell unoccupied).
    pub fn free_at(&self, row: f32, col: f32) -> bool {
        row >= 0.0 && col >= 0.0 && !self.occupied(row as i32, col as i32)
    }

    /// Marks the axis-aligned pixel rectangle [r0, r1) x [c0, c1) occupied (clipped to the map).
    pub fn fill_rect_px(&mut self, r0: i32, c0: i32, r1: i32, c1: i32) {
        for r in r0.max(0)..r1.min(MAP_H as i32) {
            for c in c0.max(0)..c1.min(MAP_W as i32) {
                self.cells[r as usize * MAP_W + c as usize] = 1;
            }
        }
    }

    /// Marks every pixel whose centre lies within `margin_m` of `footprint` as occupied.
    /// The margin inflates obstacles by the vehicle radius so a free path is a flyable path.
    pub fn rasterise(&mut self, frame: &MapFrame, footprint: &Footprint, margin_m: f32) {
        let (cn, ce) = footprint.centre();
        let reach = footprint.bounding_radius() + margin_m;
        let (rc, cc) = frame.to_px(cn, ce);
        let rr = reach / frame.m_per_px + 1.0;
        let r0 = (rc - rr).floor().max(0.0) as usize;
        let r1 = ((rc + rr).ceil().max(0.0) as usize).min(MAP_H);
        let c0 = (cc - rr).floor().max(0.0) as usize;
        let c1 = ((cc + rr).ceil().max(0.0) as usize).min(MAP_W);
        for r in r0..r1 {
            for c in c0..c1 {
                let (n, e) = frame.to_m(r as f32 + 0.5, c as f32 + 0.5);
                if footprint.contains(n, e, margin_m) {
                    self.cells[r * MAP_W + c] = 1;
                }
            }
        }
    }

    /// Whether the straight segment between two px positions stays inside the map and off
    /// occupied cells (sampled every 0.5 px, both ends included).
    pub fn segment_free(&self, from: (f32, f32), to: (f32, f32)) -> bool {
        let (dr, dc) = (to.0 - from.0, to.1 - from.1);
        let n = ((dr * dr + dc * dc).sqrt() * 2.0).ceil().max(1.0) as i32;
        (0..=n).all(|i| {
            let s = i as f32 / n as f32;
            self.free_at(from.0 + s * dr, from.1 + s * dc)
        })
    }

    /// Writes the planner observation (paper, Fig. 3) into `out`, `MAP_C * MAP_H * MAP_W`
    /// floats, channel-major: channel 0 = 1.0 on occupied cells, channel 1 = 1.0 on a disc of
    /// `MARK_RADIUS_PX` around the goal, channel 2 = the same around the current position;
    /// everything else 0.0. Returns `false` (and writes nothing) if `out` has the wrong length.
    pub fn encode_observation(&self, position_px: (f32, f32), goal_px: (f32, f32), out: &mut [f32]) -> bool {
        if out.len() != MAP_C * MAP_H * MAP_W {
            return false;
        }
        let plane = MAP_H * MAP_W;
        for (o, &c) in out[..plane].iter_mut().zip(&self.cells) {
            *o = c as f32;
        }
        out[plane..].fill(0.0);
        for (ch, (pr, pc)) in [(1usize, goal_px), (2usize, position_px)] {
            let rad = MARK_RADIUS_PX;
            let r0 = (pr - rad).floor().max(0.0) as usize;
            let r1 = ((pr + rad).ceil().max(0.0) as usize + 1).min(MAP_H);
            let c0 = (pc - rad).floor().max(0.0) as usize;
            let c1 = ((pc + rad).ceil().max(0.0) as usize + 1).min(MAP_W);
            for r in r0..r1 {
                for c in c0..c1 {
                    let (dr, dc) = (r as f32 + 0.5 - pr, c as f32 + 0.5 - pc);
                    if dr * dr + dc * dc <= rad * rad {
                        out[ch * plane + r * MAP_W + c] = 1.0;
                    }
                }
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rasterised_circle_covers_its_area_and_frame_round_trips() {
        let frame = MapFrame::centred(0.0, 0.0, 0.5);
        let (r, c) = frame.to_px(3.0, -4.0);
        let (n, e) = frame.to_m(r, c);
        assert!((n - 3.0).abs() < 1e-5 && (e + 4.0).abs() < 1e-5);
        let mut g = GridMap::new();
        g.rasterise(&frame, &Footprint::Circle { x: 0.0, y: 0.0, r: 2.0 }, 0.0);
        let filled = g.cells().iter().filter(|&&c| c != 0).count() as f32;
        // pi r^2 / px^2 = 12.57 / 0.25 = 50.3 px
        assert!((filled - 50.3).abs() < 6.0, "filled {filled}");
        assert!(g.occupied(60, 80));
        assert!(!g.occupied(0, 0));
        assert!(g.occupied(-1, 0));
    }

    #[test]
    fn observation_has_obstacles_goal_and_position_in_their_channels() {
        let mut g = GridMap::new();
        g.fill_rect_px(10, 10, 20, 20);
        let mut obs = vec![0.0; MAP_C * MAP_H * MAP_W];
        assert!(g.encode_observation((100.0, 100.0), (30.0, 140.0), &mut obs));
        let plane = MAP_H * MAP_W;
        assert_eq!(obs[15 * MAP_W + 15], 1.0);
        assert_eq!(obs[plane + 30 * MAP_W + 140], 1.0);
        assert_eq!(obs[2 * plane + 100 * MAP_W + 100], 1.0);
        assert_eq!(obs[2 * plane + 30 * MAP_W + 140], 0.0);
        assert!(!g.encode_observation((0.0, 0.0), (0.0, 0.0), &mut obs[1..]));
    }
}
