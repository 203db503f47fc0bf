//! The forward monocular camera: 320x240 RGB (and depth) rendered from the world geometry.
//!
//! Mount: on the body's forward axis, `mount_forward_m` ahead of and `mount_down_m` below the
//! centre, looking along the heading; roll and pitch are stabilised (a gimbal), so the horizon
//! is level. That makes every obstacle's vertical edge an image column, and the renderer
//! exploits it: one 2-D ray per column against the analytic footprints (after culling to the
//! view wedge), then a walk down the column's few sorted hits per pixel. Pinhole model,
//! horizontal field of view `hfov_deg`, principal point at the image centre.
//!
//! Visual cues for the encoder: per-obstacle colour and texture (bark, bricks, stripes,
//! leaves, posters), Lambert shading from a sun, a tiled ground with noise, a sky gradient and
//! exponential distance fog. Domain randomisation (sun, fog, colour gains, ground palette) is
//! drawn from a seed when `randomise` is on.

use crate::world::{Obstacle, Scenario, Texture};

/// Camera settings.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {
    /// Image width, px.
    pub width: u32,
    /// Image height, px.
    pub height: u32,
    /// Horizontal field of view, degrees.
    pub hfov_deg: f32,
    /// Camera ahead of the body centre, m.
    pub mount_forward_m: f32,
    /// Camera below the body centre, m.
    pub mount_down_m: f32,
    /// Nothing farther than this is drawn (fog has hidden it), m.
    pub max_range_m: f32,
    /// Fog distance: contrast falls to 1/e at this range, m.
    pub fog_m: f32,
    /// Draw sun, fog and colour gains from a seed (see `Camera::randomise`).
    pub randomise: bool,
}

impl Default for CameraConfig {
    fn default() -> Self {
        CameraConfig { width: 320, height: 240, hfov_deg: 90.0, mount_forward_m: 0.1, mount_down_m: 0.05, max_range_m: 60.0, fog_m: 45.0, randomise: false }
    }
}

/// Where the camera is: position and heading (level by construction).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraPose {
    /// North, m (local NED).
    pub north_m: f32,
    /// East, m (local NED).
    pub east_m: f32,
    /// Height above ground, m.
    pub altitude_m: f32,
    /// Heading, rad, from north towards east.
    pub yaw_rad: f32,
}

#[derive(Debug, Clone, Copy)]
struct Lighting {
    sun: [f32; 3],
    ambient: f32,
    fog_m: f32,
    gain: [f32; 3],
    ground_a: [f32; 3],
    ground_b: [f32; 3],
    sky_horizon: [f32; 3],
    sky_zenith: [f32; 3],
}

impl Lighting {
    fn default_for(cfg: &CameraConfig) -> Self {
        let (az, el) = (0.8f32, 0.9f32);
        Lighting {
            sun: [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()],
            ambient: 0.45,
            fog_m: cfg.fog_m,
            gain: [1.0, 1.0, 1.0],
            ground_a: [105.0, 125.0, 70.0],
            ground_b: [120.0, 110.0, 85.0],
            sky_horizon: [200.0, 215.0, 230.0],
            sky_zenith: [90.0, 140.0, 210.0],
        }
    }
}

#[derive(Debug, Clone, Copy, Default)]
struct ColHit {
    t: f32,
    nx: f32,
    ny: f32,
    u: f32,
    obstacle: u32,
}

const MAX_HITS: usize = 24;
const FOG_LUT: usize = 2048;

/// A renderer with its buffers allocated once.
pub struct Camera {
    cfg: CameraConfig,
    /// Per column: angle from the optical axis (rad, positive right) and 1/cos of it.
    col_angle: Vec<f32>,
    col_secant: Vec<f32>,
    /// Per row: upward slope of the ray per unit forward distance.
    row_slope: Vec<f32>,
    /// Obstacles in view this frame: index and the column range their bounding disc spans.
    candidates: Vec<(u32, u16, u16)>,
    focal_px: f32,
    /// exp(-d / fog) sampled every `max_range / FOG_LUT` m.
    fog_lut: Vec<f32>,
    hits: Vec<ColHit>,
    light: Lighting,
}

#[inline]
fn hash3(a: i32, b: i32, c: u32) -> u32 {
    let mut h = (a as u32).wrapping_mul(0x8da6_b343) ^ (b as u32).wrapping_mul(0xd816_3841) ^ c.wrapping_mul(0xcb1a_b31f);
    h ^= h >> 13;
    h = h.wrapping_mul(0x5bd1_e995);
    h ^ (h >> 15)
}

#[inline]
fn unit(h: u32) -> f32 {
    (h & 0xffff) as f32 / 65535.0
}

impl Camera {
    /// Builds a camera; refuses sizes or angles it cannot render.
    pub fn new(cfg: CameraConfig) -> Result<Camera, String> {
        if cfg.width == 0 || cfg.height == 0 || cfg.width > 4096 || cfg.height > 4096 {
            return Err(format!("width x height = {} x {}: each must be 1..=4096 px", cfg.width, cfg.height));
        }
        if !(cfg.hfov_deg > 10.0 && cfg.hfov_deg < 170.0) {
            return Err(format!("hfov_deg = {}: must be between 10 and 170", cfg.hfov_deg));
        }
        if !(cfg.max_range_m > 1.0 && cfg.fog_m > 0.0) {
            return Err("max_range_m must be > 1 and fog_m > 0".into());
        }
        let w = cfg.width as usize;
        let h = cfg.height as usize;
        let f = 0.5 * w as f32 / (0.5 * cfg.hfov_deg.to_radians()).tan();
        let cx = 0.5 * w as f32;
        let cy = 0.5 * h as f32;
        let col_angle: Vec<f32> = (0..w).map(|c| ((c as f32 + 0.5 - cx) / f).atan()).collect();
        let col_secant = col_angle.iter().map(|a| 1.0 / a.cos()).collect();
        let row_slope = (0..h).map(|r| (cy - (r as f32 + 0.5)) / f).collect();
        let light = Lighting::default_for(&cfg);
        let mut cam = Camera { light, cfg, col_angle, col_secant, row_slope, candidates: Vec::with_capacity(1024), focal_px: f, fog_lut: vec![0.0; FOG_LUT + 1], hits: vec![ColHit::default(); MAX_HITS] };
        cam.fill_fog_lut();
        Ok(cam)
    }

    fn fill_fog_lut(&mut self) {
        let step = self.cfg.max_range_m / FOG_LUT as f32;
        let fog = self.light.fog_m;
        for (i, v) in self.fog_lut.iter_mut().enumerate() {
            *v = (-(i as f32 * step) / fog).exp();
        }
    }

    /// Draws sun direction, ambient light, fog, colour gains and ground palette from `seed`
    /// when `randomise` is set; otherwise keeps the fixed defaults.
    pub fn randomise(&mut self, seed: u64) {
        if !self.cfg.randomise {
            return;
        }
        let r = |i: u32| unit(hash3(seed as i32, (seed >> 32) as i32, i));
        let az = r(1) * std::f32::consts::TAU;
        let el = 0.35 + 0.9 * r(2);
        let mut l = Lighting::default_for(&self.cfg);
        l.sun = [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()];
        l.ambient = 0.3 + 0.3 * r(3);
        l.fog_m = self.cfg.fog_m * (0.6 + 0.8 * r(4));
        l.gain = [0.8 + 0.4 * r(5), 0.8 + 0.4 * r(6), 0.8 + 0.4 * r(7)];
        let palettes = [([105.0, 125.0, 70.0], [120.0, 110.0, 85.0]), ([140.0, 130.0, 100.0], [120.0, 115.0, 95.0]), ([80.0, 100.0, 60.0], [95.0, 115.0, 65.0]), ([130.0, 130.0, 130.0], [110.0, 110.0, 115.0])];
        let (a, b) = palettes[(hash3(seed as i32, 9, 9) % palettes.len() as u32) as usize];
        l.ground_a = a;
        l.ground_b = b;
        let haze = 0.85 + 0.3 * r(8);
        l.sky_horizon = [200.0 * haze, 215.0 * haze, 230.0_f32.min(230.0 * haze)];
        self.light = l;
        self.fill_fog_lut();
    }

    /// Settings in force.
    pub fn config(&self) -> &CameraConfig {
        &self.cfg
    }

    fn obstacle_colour(&self, o: &Obstacle, id: u32, u: f32, z: f32) -> [f32; 3] {
        let base = [o.colour[0] as f32, o.colour[1] as f32, o.colour[2] as f32];
        let k = match o.texture {
            Texture::Plain => 0.92 + 0.08 * unit(hash3((u * 4.0).floor() as i32, (z * 4.0).floor() as i32, id)),
            Texture::Bark => 0.7 + 0.3 * unit(hash3((u * 12.0).floor() as i32, (z * 1.5).floor() as i32, id)),
            Texture::Leaves => 0.6 + 0.45 * unit(hash3((u * 5.0).floor() as i32, (z * 5.0).floor() as i32, id)),
            Texture::Bricks => {
                let row = (z / 0.3).floor() as i32;
                let off = if row & 1 == 0 { 0.0 } else { 0.35 };
                let fu = ((u + off) / 0.7).fract();
                let fz = (z / 0.3).fract();
                if fu < 0.07 || fz < 0.1 { 0.6 } else { 0.85 + 0.15 * unit(hash3(((u + off) / 0.7).floor() as i32, row, id)) }
            }
            Texture::Stripes => if ((z / 0.5).floor() as i32) & 1 == 0 { 1.0 } else { 0.55 },
            Texture::Panel => {
                let h = hash3((u / 0.6).floor() as i32, (z / 0.6).floor() as i32, id);
                let tint = [0.5 + 0.6 * unit(h), 0.5 + 0.6 * unit(h >> 5), 0.5 + 0.6 * unit(h >> 10)];
                return [base[0] * tint[0], base[1] * tint[1], base[2] * tint[2]];
            }
        };
        [base[0] * k, base[1] * k, base[2] * k]
    }

    /// Culls `scenario` to the obstacles whose bounding disc lies in the view wedge and range
    /// of `pose`, with the column range each spans (into `candidates`): shared by `render` and
    /// `mark_visible`, so both agree on what is in view.
    fn cull(&mut self, scenario: &Scenario, pose: &CameraPose) {
        let (ox, oy) = (pose.north_m, pose.east_m);
        let w = self.cfg.width as usize;
        let half_fov = 0.5 * self.cfg.hfov_deg.to_radians();
        let max_r = self.cfg.max_range_m;
        self.candidates.clear();
        let (f, cxp) = (self.focal_px, 0.5 * w as f32);
        let last_col = (w - 1) as f32;
        for (i, o) in scenario.obstacles.iter().enumerate() {
            let (cx, cy) = o.footprint.centre();
            let (dx, dy) = (cx - ox, cy - oy);
            let d = (dx * dx + dy * dy).sqrt();
            let br = o.footprint.bounding_radius();
            if d - br > max_r {
                continue;
            }
            let (mut c0, mut c1) = (0.0f32, last_col);
            if d > br * 1.02 + 0.05 {
                let bearing = dy.atan2(dx) - pose.yaw_rad;
                let rel = (bearing + std::f32::consts::PI).rem_euclid(std::f32::consts::TAU) - std::f32::consts::PI;
                let half = ((br + 0.05) / d).min(1.0).asin() + 0.01;
                if rel.abs() > half_fov + half {
                    continue;
                }
                let lo = (rel - half).max(-half_fov);
                let hi = (rel + half).min(half_fov);
                c0 = (f * lo.tan() + cxp - 0.5).floor().clamp(0.0, last_col);
                c1 = (f * hi.tan() + cxp - 0.5).ceil().clamp(0.0, last_col);
            }
            self.candidates.push((i as u32, c0 as u16, c1 as u16));
        }
    }

    /// For each image column, the nearest obstacle surface on its horizontal ray at the
    /// camera's height within range, as (range m, obstacle index), occlusion included: what
    /// the frame shows at eye level. Shared by `mark_visible` and `eye_level_ranges`.
    fn eye_level_hits(&mut self, scenario: &Scenario, pose: &CameraPose, mut each: impl FnMut(usize, Option<(f32, u32)>)) {
        self.cull(scenario, pose);
        let (ox, oy, cam_h) = (pose.north_m, pose.east_m, pose.altitude_m);
        for c in 0..self.cfg.width as usize {
            let (dy, dx) = (pose.yaw_rad + self.col_angle[c]).sin_cos();
            let mut best: Option<(f32, u32)> = None;
            for &(i, c0, c1) in &self.candidates {
                if (c as u16) < c0 || (c as u16) > c1 {
                    continue;
                }
                let o = &scenario.obstacles[i as usize];
                if cam_h < o.bottom_m || cam_h > o.top_m {
                    continue;
                }
                if let Some(hh) = o.footprint.ray_hit(ox, oy, dx, dy) {
                    if hh.t <= self.cfg.max_range_m && best.is_none_or(|(t, _)| hh.t < t) {
                        best = Some((hh.t, i));
                    }
                }
            }
            each(c, best);
        }
    }

    /// Marks in `seen` (one flag per obstacle of `scenario`; other lengths are left untouched)
    /// every obstacle that is the nearest surface on some column's eye-level ray: for the
    /// visible-only expert (`avoid_expert`), whose labels must not use what the camera cannot show.
    pub fn mark_visible(&mut self, scenario: &Scenario, pose: &CameraPose, seen: &mut [bool]) {
        if seen.len() != scenario.obstacles.len() {
            return;
        }
        self.eye_level_hits(scenario, pose, |_, hit| {
            if let Some((_, i)) = hit {
                seen[i as usize] = true;
            }
        });
    }

    /// Range to the nearest obstacle on each column's eye-level ray, m (`width` floats; the
    /// camera's max range where the ray hits nothing; other lengths are left untouched): a
    /// privileged range scan of what the frame shows, for perception targets and probes.
    pub fn eye_level_ranges(&mut self, scenario: &Scenario, pose: &CameraPose, ranges: &mut [f32]) {
        if ranges.len() != self.cfg.width as usize {
            return;
        }
        let max_r = self.cfg.max_range_m;
        self.eye_level_hits(scenario, pose, |c, hit| ranges[c] = hit.map_or(max_r, |(t, _)| t));
    }

    /// Renders `scenario` seen from `pose` into `rgb` (w*h*3 bytes) and/or `depth` (w*h
    /// floats, m along the ray; sky and beyond range = `max_range_m`). Buffers of the wrong
    /// length are left untouched.
    pub fn render(&mut self, scenario: &Scenario, pose: &CameraPose, rgb: Option<&mut [u8]>, depth: Option<&mut [f32]>) {
        let h = self.cfg.height as usize;
        self.render_rows(scenario, pose, 0..h, rgb, depth);
    }

    /// [`Self::render`] of the image rows `rows` only (top row 0), into buffers of
    /// `rows.len() * w * 3` bytes and/or `rows.len() * w` floats, row `rows.start` first: each
    /// pixel exactly as the whole image has it, at the cost of its rows (a horizon band of depth
    /// for a scan costs an eighth of a frame). Rows past the image bottom are cut; buffers of the
    /// wrong length are left untouched.
    pub fn render_rows(&mut self, scenario: &Scenario, pose: &CameraPose, rows: std::ops::Range<usize>, mut rgb: Option<&mut [u8]>, mut depth: Option<&mut [f32]>) {
        let w = self.cfg.width as usize;
        let rows = rows.start.min(self.cfg.height as usize)..rows.end.min(self.cfg.height as usize);
        let h = rows.len();
        if rgb.as_ref().is_some_and(|b| b.len() != w * h * 3) {
            rgb = None;
        }
        if depth.as_ref().is_some_and(|b| b.len() != w * h) {
            depth = None;
        }
        if h == 0 || (rgb.is_none() && depth.is_none()) {
            return;
        }
        let (ox, oy, cam_h) = (pose.north_m, pose.east_m, pose.altitude_m);
        let max_r = self.cfg.max_range_m;
        self.cull(scenario, pose);
        let l = self.light;
        let lut_k = FOG_LUT as f32 / max_r;
        for c in 0..w {
            let ang = pose.yaw_rad + self.col_angle[c];
            let (dy, dx) = ang.sin_cos();
            let sec = self.col_secant[c];
            // Gather the column's hits, nearest first (insertion into a fixed buffer).
            let mut n = 0usize;
            for &(i, c0, c1) in &self.candidates {
                if (c as u16) < c0 || (c as u16) > c1 {
                    continue;
                }
                let o = &scenario.obstacles[i as usize];
                if let Some(hh) = o.footprint.ray_hit(ox, oy, dx, dy) {
                    if hh.t > max_r {
                        continue;
                    }
                    let item = ColHit { t: hh.t, nx: hh.nx, ny: hh.ny, u: hh.u, obstacle: i };
                    let mut j = n.min(MAX_HITS - 1);
                    if n == MAX_HITS && self.hits[MAX_HITS - 1].t <= item.t {
                        continue;
                    }
                    while j > 0 && self.hits[j - 1].t > item.t {
                        self.hits[j] = self.hits[j - 1];
                        j -= 1;
                    }
                    self.hits[j] = item;
                    n = (n + 1).min(MAX_HITS);
                }
            }
            let shade_side = |nx: f32, ny: f32| l.ambient + (1.0 - l.ambient) * (nx * l.sun[0] + ny * l.sun[1]).max(0.0) * 1.2;
            for r in rows.clone() {
                // Upward slope per unit of horizontal distance along this column's ray.
                let k = self.row_slope[r] / sec;
                let along = (1.0 + k * k).sqrt();
                let t_ground = if k < 0.0 { cam_h / -k } else { f32::INFINITY };
                let mut colour = [0.0f32; 3];
                let mut dist = f32::INFINITY;
                for hit in &self.hits[..n] {
                    if hit.t >= t_ground {
                        break;
                    }
                    let o = &scenario.obstacles[hit.obstacle as usize];
                    let z = cam_h + k * hit.t;
                    if z >= o.bottom_m && z <= o.top_m {
                        let a = self.obstacle_colour(o, hit.obstacle, hit.u, z);
                        let s = shade_side(hit.nx, hit.ny);
                        colour = [a[0] * s, a[1] * s, a[2] * s];
                        dist = hit.t * along;
                        break;
                    }
                    // Looking down onto the top face, or up into the underside.
                    let cap_z = if z > o.top_m && k < 0.0 { Some(o.top_m) } else if z < o.bottom_m && k > 0.0 { Some(o.bottom_m) } else { None };
                    if let Some(zc) = cap_z {
                        let tc = (zc - cam_h) / k;
                        if tc < t_ground && o.footprint.contains(ox + tc * dx, oy + tc * dy, 0.0) {
                            let (px, py) = (ox + tc * dx, oy + tc * dy);
                            let a = self.obstacle_colour(o, hit.obstacle, px + py, zc);
                            let s = if zc == o.top_m { l.ambient + (1.0 - l.ambient) * l.sun[2] } else { l.ambient * 0.8 };
                            colour = [a[0] * s, a[1] * s, a[2] * s];
                            dist = tc * along;
                            break;
                        }
                    }
                }
                if dist.is_infinite() {
                    if t_ground <= max_r {
                        let (gx, gy) = (ox + t_ground * dx, oy + t_ground * dy);
                        let (ix, iy) = ((gx * 0.5).floor() as i32, (gy * 0.5).floor() as i32);
                        let tile = if (ix + iy) & 1 == 0 { l.ground_a } else { l.ground_b };
                        let n = 0.85 + 0.3 * unit(hash3((gx * 3.0).floor() as i32, (gy * 3.0).floor() as i32, 7));
                        let s = l.ambient + (1.0 - l.ambient) * l.sun[2];
                        colour = [tile[0] * n * s, tile[1] * n * s, tile[2] * n * s];
                        dist = t_ground * along;
                    } else {
                        let e = (k / along).clamp(0.0, 1.0).sqrt();
                        colour = [
                            l.sky_horizon[0] + (l.sky_zenith[0] - l.sky_horizon[0]) * e,
                            l.sky_horizon[1] + (l.sky_zenith[1] - l.sky_horizon[1]) * e,
                            l.sky_horizon[2] + (l.sky_zenith[2] - l.sky_horizon[2]) * e,
                        ];
                    }
                }
                let idx = (r - rows.start) * w + c;
                if let Some(d) = depth.as_deref_mut() {
                    d[idx] = dist.min(max_r);
                }
                if let Some(img) = rgb.as_deref_mut() {
                    let fog = if dist.is_finite() { self.fog_lut[((dist * lut_k) as usize).min(FOG_LUT)] } else { 1.0 };
                    let is_sky = dist.is_infinite();
                    for ch in 0..3 {
                        let v = if is_sky { colour[ch] } else { (colour[ch] * l.gain[ch]) * fog + l.sky_horizon[ch] * (1.0 - fog) };
                        img[idx * 3 + ch] = v.clamp(0.0, 255.0) as u8;
                    }
                }
            }
        }
    }
}
