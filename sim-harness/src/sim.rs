//! One vehicle in one scenario: rapier3d integrates the rigid body at a fixed physics rate,
//! the cascaded controller turns the current command into rotor thrusts, and contacts with
//! world geometry are reported as collisions.

use crate::camera::{Camera, CameraConfig, CameraPose};
use crate::control::{Command, ControlState, Controller, ControllerGains};
use crate::vehicle::{Motors, QuadParams};
use crate::world::Scenario;
pub use nav_core::scenario::nearest_obstacle_distance;
use rapier3d::math::{Rot3 as Quat, Vec3};
use rapier3d::prelude::*;

/// Simulator settings.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// Physics and controller rate, Hz (>= 200).
    pub physics_hz: u32,
    /// Airframe.
    pub vehicle: QuadParams,
    /// Controller gains.
    pub gains: ControllerGains,
    /// Camera.
    pub camera: CameraConfig,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig { physics_hz: 250, vehicle: QuadParams::default(), gains: ControllerGains::default(), camera: CameraConfig::default() }
    }
}

/// Errors building a simulator.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// Physics rate out of range.
    #[error("physics_hz = {0}: must be between 200 and 2000 Hz")]
    PhysicsRate(u32),
    /// Camera settings out of range.
    #[error("camera: {0}")]
    Camera(String),
}

/// Vehicle state in the local NED frame (origin at the arena centre on the ground).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct VehicleState {
    /// Position, m, local NED (z down: altitude is -z).
    pub position_ned_m: [f32; 3],
    /// Velocity, m/s, local NED.
    pub velocity_ned_mps: [f32; 3],
    /// Body-to-NED attitude quaternion (w, x, y, z).
    pub attitude_wxyz: [f32; 4],
    /// Roll, pitch, yaw (ZYX Tait-Bryan), rad.
    pub euler_rad: [f32; 3],
    /// Body rates p, q, r, rad/s, FRD.
    pub body_rates_rps: [f32; 3],
    /// Resting on the ground with rotors below hover thrust.
    pub landed: bool,
}

/// A collision with world geometry (the ground excepted).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Collision {
    /// Index into `Scenario::obstacles`.
    pub obstacle: usize,
    /// Simulation time of first contact, s.
    pub time_s: f64,
}

const GROUND_TAG: u128 = u128::MAX;

/// The simulator.
pub struct Sim {
    cfg: SimConfig,
    scenario: Scenario,
    world: PhysicsWorld,
    body: RigidBodyHandle,
    collider: ColliderHandle,
    controller: Controller,
    motors: Motors,
    command: Command,
    steps: u64,
    collision: Option<Collision>,
    camera: Camera,
    last_thrust_n: f32,
}

fn quat_to_euler(q: Quat) -> [f32; 3] {
    let (w, x, y, z) = (q.w, q.x, q.y, q.z);
    let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    [roll, pitch, yaw]
}

impl Sim {
    /// Builds the world for `scenario`; the vehicle stands landed at the spawn, disarmed.
    pub fn new(scenario: &Scenario, cfg: SimConfig) -> Result<Sim, SimError> {
        if !(200..=2000).contains(&cfg.physics_hz) {
            return Err(SimError::PhysicsRate(cfg.physics_hz));
        }
        let camera = Camera::new(cfg.camera).map_err(SimError::Camera)?;
        let mut world = PhysicsWorld::new();
        world.gravity = Vec3::new(0.0, 0.0, 9.81);
        world.integration_parameters.dt = 1.0 / cfg.physics_hz as f32;
        let h = scenario.half_extent_m + 10.0;
        world.insert(
            RigidBodyBuilder::fixed().translation(Vec3::new(0.0, 0.0, 0.5)),
            ColliderBuilder::cuboid(h, h, 0.5).user_data(GROUND_TAG).friction(0.8),
        );
        // Rapier's cylinder axis is y; NED obstacles stand along z.
        let to_z = Quat::from_rotation_x(std::f32::consts::FRAC_PI_2);
        for (i, o) in scenario.obstacles.iter().enumerate() {
            let half_h = 0.5 * (o.top_m - o.bottom_m);
            let zc = -(o.bottom_m + half_h);
            let (builder, pos) = match o.footprint {
                nav_core::geometry::Footprint::Circle { x, y, r } => (ColliderBuilder::cylinder(half_h, r), Pose::from_parts(Vec3::new(x, y, zc), to_z)),
                nav_core::geometry::Footprint::Rect { x, y, hx, hy, yaw } => (ColliderBuilder::cuboid(hx, hy, half_h), Pose::from_parts(Vec3::new(x, y, zc), Quat::from_rotation_z(yaw))),
            };
            world.insert(RigidBodyBuilder::fixed().pose(pos), builder.user_data(i as u128));
        }
        let p = cfg.vehicle;
        let (body, collider) = world.insert(
            RigidBodyBuilder::dynamic()
                .translation(Vec3::new(scenario.spawn.north_m, scenario.spawn.east_m, -p.collision_radius_m))
                .rotation(Vec3::new(0.0, 0.0, scenario.spawn.yaw_rad))
                .can_sleep(false),
            ColliderBuilder::ball(p.collision_radius_m)
                .mass_properties(MassProperties::new(Vec3::ZERO, p.mass_kg, Vec3::from(p.inertia_kgm2)))
                .active_events(ActiveEvents::COLLISION_EVENTS)
                .friction(0.8)
                .restitution(0.0),
        );
        Ok(Sim {
            controller: Controller::new(cfg.gains),
            cfg,
            scenario: scenario.clone(),
            world,
            body,
            collider,
            motors: Motors::default(),
            command: Command::Idle,
            steps: 0,
            collision: None,
            camera,
            last_thrust_n: 0.0,
        })
    }

    /// The scenario being simulated.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// The configuration in force.
    pub fn config(&self) -> &SimConfig {
        &self.cfg
    }

    /// Physics step, s.
    pub fn dt_s(&self) -> f64 {
        1.0 / self.cfg.physics_hz as f64
    }

    /// Simulation time since construction, s.
    pub fn time_s(&self) -> f64 {
        self.steps as f64 * self.dt_s()
    }

    /// Replaces the command the controller tracks.
    pub fn set_command(&mut self, cmd: Command) {
        self.command = cmd;
    }

    /// The command being tracked.
    pub fn command(&self) -> Command {
        self.command
    }

    /// Puts the vehicle at (north, east, altitude above ground) m with heading `yaw_rad`, at
    /// rest; rotors spun up to hover if airborne. Integrators reset; collision flag cleared.
    pub fn teleport(&mut self, north_m: f32, east_m: f32, altitude_m: f32, yaw_rad: f32) {
        let p = self.cfg.vehicle;
        let z = -altitude_m.max(p.collision_radius_m);
        let b = &mut self.world.bodies[self.body];
        b.set_position(Pose::from_parts(Vec3::new(north_m, east_m, z), Quat::from_rotation_z(yaw_rad)), true);
        b.set_linvel(Vec3::ZERO, true);
        b.set_angvel(Vec3::ZERO, true);
        self.controller.reset();
        let hover_w = ((p.mass_kg * 9.81 / 4.0) / p.thrust_coeff).sqrt();
        self.motors.speed_rps = if altitude_m > p.collision_radius_m + 0.05 { [hover_w; 4] } else { [0.0; 4] };
        self.collision = None;
    }

    fn control_state(&self) -> ControlState {
        let b = &self.world.bodies[self.body];
        let q = *b.rotation();
        ControlState { position: b.translation(), velocity: b.linvel(), attitude: q, body_rates: q.inverse() * b.angvel() }
    }

    /// Advances one physics step.
    pub fn step(&mut self) {
        let dt = self.dt_s() as f32;
        let p = self.cfg.vehicle;
        let s = self.control_state();
        let thrust_cmd = self.controller.update(&p, &self.command, &s, dt);
        self.motors.update(&p, &thrust_cmd, dt);
        let (thrust, torque_body) = p.wrench(&self.motors.speed_rps);
        self.last_thrust_n = thrust;
        let force = s.attitude * Vec3::new(0.0, 0.0, -thrust) - p.linear_drag_ns_per_m * s.velocity;
        let torque = s.attitude * (torque_body - p.angular_drag_nms_per_rad * s.body_rates);
        {
            let b = &mut self.world.bodies[self.body];
            b.reset_forces(true);
            b.reset_torques(true);
            b.add_force(force, true);
            b.add_torque(torque, true);
        }
        self.world.step();
        self.steps += 1;
        if self.collision.is_none() {
            let hit = self.world.contact_pairs_with(self.collider).find_map(|pair| {
                if !pair.has_any_active_contact() {
                    return None;
                }
                let other = if pair.collider1 == self.collider { pair.collider2 } else { pair.collider1 };
                let tag = self.world.colliders.get(other)?.user_data;
                (tag != GROUND_TAG).then_some(tag as usize)
            });
            if let Some(obstacle) = hit {
                self.collision = Some(Collision { obstacle, time_s: self.time_s() });
            }
        }
    }

    /// Advances whole physics steps covering `dt_s` seconds (rounded to the nearest step).
    pub fn step_for(&mut self, dt_s: f64) {
        let n = (dt_s * self.cfg.physics_hz as f64).round() as u64;
        for _ in 0..n {
            self.step();
        }
    }

    /// Current vehicle state.
    pub fn state(&self) -> VehicleState {
        let b = &self.world.bodies[self.body];
        let q = *b.rotation();
        let pos = b.translation();
        let vel = b.linvel();
        let rates = q.inverse() * b.angvel();
        let p = self.cfg.vehicle;
        let on_ground = -pos.z <= p.collision_radius_m + 0.03;
        VehicleState {
            position_ned_m: pos.into(),
            velocity_ned_mps: vel.into(),
            attitude_wxyz: [q.w, q.x, q.y, q.z],
            euler_rad: quat_to_euler(q),
            body_rates_rps: rates.into(),
            landed: on_ground && vel.length() < 0.3 && self.last_thrust_n < 0.9 * p.mass_kg * 9.81,
        }
    }

    /// First collision with an obstacle since construction or the last `teleport`.
    pub fn collision(&self) -> Option<Collision> {
        self.collision
    }

    /// Distance from the vehicle centre to the nearest obstacle surface (walls included,
    /// ground excluded), m: the `d_nst` of eq. 9.
    pub fn nearest_obstacle_m(&self) -> f32 {
        let pos = self.world.bodies[self.body].translation();
        nearest_obstacle_distance(&self.scenario, pos.x, pos.y, -pos.z)
    }

    /// Where the camera is this instant.
    pub fn camera_pose(&self) -> CameraPose {
        let s = self.state();
        let yaw = s.euler_rad[2];
        let c = self.cfg.camera;
        CameraPose {
            north_m: s.position_ned_m[0] + c.mount_forward_m * yaw.cos(),
            east_m: s.position_ned_m[1] + c.mount_forward_m * yaw.sin(),
            altitude_m: -s.position_ned_m[2] - c.mount_down_m,
            yaw_rad: yaw,
        }
    }

    /// Renders the camera image into `rgb` (width * height * 3 bytes, row-major, top row first).
    pub fn render_rgb(&mut self, rgb: &mut [u8]) {
        let pose = self.camera_pose();
        self.camera.render(&self.scenario, &pose, Some(rgb), None);
    }

    /// Renders RGB and depth (m along each pixel's ray; sky = the camera's max range).
    pub fn render_rgb_depth(&mut self, rgb: &mut [u8], depth: &mut [f32]) {
        let pose = self.camera_pose();
        self.camera.render(&self.scenario, &pose, Some(rgb), Some(depth));
    }

    /// Renders the depth of image rows `rows` only (`rows.len() * width` floats, row
    /// `rows.start` first; each pixel as [`Self::render_rgb_depth`] has it): `Camera::render_rows`.
    pub fn render_depth_rows(&mut self, rows: std::ops::Range<usize>, depth: &mut [f32]) {
        let pose = self.camera_pose();
        self.camera.render_rows(&self.scenario, &pose, rows, None, Some(depth));
    }

    /// Marks in `seen` the obstacles the current camera view shows at eye level
    /// (`Camera::mark_visible`; one flag per scenario obstacle).
    pub fn mark_visible(&mut self, seen: &mut [bool]) {
        let pose = self.camera_pose();
        self.camera.mark_visible(&self.scenario, &pose, seen);
    }

    /// Eye-level range per image column of the current view, m (`Camera::eye_level_ranges`).
    pub fn eye_level_ranges(&mut self, ranges: &mut [f32]) {
        let pose = self.camera_pose();
        self.camera.eye_level_ranges(&self.scenario, &pose, ranges);
    }

    /// Re-seeds the camera's domain randomisation (no effect when it is off).
    pub fn randomise_camera(&mut self, seed: u64) {
        self.camera.randomise(seed);
    }

    /// Image width, px.
    pub fn camera_width(&self) -> usize {
        self.cfg.camera.width as usize
    }

    /// Image height, px.
    pub fn camera_height(&self) -> usize {
        self.cfg.camera.height as usize
    }
}
