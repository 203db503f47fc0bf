//! [`Vehicle`] for `sim_harness::Sim`: the only file that knows the simulator's types.

use sim_harness::{Command, Sim, VelFrame};

use crate::vehicle::{CrashInfo, Vehicle, VehicleCommand, VehicleSnapshot, VelocityFrame};

pub struct SimVehicle {
    sim: Sim,
    crash: Option<CrashInfo>,
}

impl SimVehicle {
    pub fn new(sim: Sim) -> Self {
        SimVehicle { sim, crash: None }
    }

    pub fn sim(&self) -> &Sim {
        &self.sim
    }
}

impl Vehicle for SimVehicle {
    fn snapshot(&self) -> VehicleSnapshot {
        let s = self.sim.state();
        VehicleSnapshot {
            time_s: self.sim.time_s(),
            position_ned_m: s.position_ned_m,
            velocity_ned_mps: s.velocity_ned_mps,
            attitude_wxyz: s.attitude_wxyz,
            euler_rad: s.euler_rad,
            body_rates_rps: s.body_rates_rps,
            landed: s.landed,
        }
    }

    fn command(&mut self, cmd: VehicleCommand) {
        let c = match cmd {
            VehicleCommand::Idle => Command::Idle,
            VehicleCommand::Velocity { frame, v_mps, yaw_rate_rps } => Command::Velocity {
                frame: match frame {
                    VelocityFrame::LocalNed => VelFrame::LocalNed,
                    VelocityFrame::BodyFrd => VelFrame::BodyFrd,
                },
                v_mps,
                yaw_rate_rps,
            },
            VehicleCommand::Position { ned_m, yaw_rad } => Command::Position { ned_m, yaw_rad },
        };
        self.sim.set_command(c);
    }

    fn advance_to(&mut self, t_s: f64) {
        let dt = t_s - self.sim.time_s();
        if dt > 0.0 {
            self.sim.step_for(dt);
        }
        if self.crash.is_none() && self.sim.collision().is_some() {
            let s = self.sim.state();
            let v = s.velocity_ned_mps;
            self.crash = Some(CrashInfo {
                position_ned_m: s.position_ned_m,
                speed_mps: (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt(),
            });
        }
    }

    fn crash(&self) -> Option<CrashInfo> {
        self.crash
    }

    fn nearest_obstacle_m(&self) -> f32 {
        self.sim.nearest_obstacle_m()
    }

    fn camera_size(&self) -> (usize, usize) {
        (self.sim.camera_width(), self.sim.camera_height())
    }

    fn render_rgb(&mut self, rgb: &mut [u8]) {
        self.sim.render_rgb(rgb);
    }
}
