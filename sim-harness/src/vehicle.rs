//! The airframe: a 450-class quadrotor in X configuration with four rotors, first-order motor
//! lag, rotor reaction torque and linear drag. Rapier integrates the rigid body; this module
//! turns motor commands into the body force and torque that rapier is given each step.

use rapier3d::math::{Mat3, Vec3};

/// Physical parameters of the vehicle. Defaults describe a ~1.5 kg F450-style quadrotor.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct QuadParams {
    /// Take-off mass, kg.
    pub mass_kg: f32,
    /// Principal moments of inertia about body x (forward), y (right), z (down), kg m^2.
    pub inertia_kgm2: [f32; 3],
    /// Distance from the centre to each rotor axis, m (450 mm motor-to-motor diagonal).
    pub arm_m: f32,
    /// Rotor thrust coefficient: thrust = k_f * omega^2, N / (rad/s)^2.
    pub thrust_coeff: f32,
    /// Rotor drag-torque coefficient: reaction torque = k_m * omega^2, N m / (rad/s)^2.
    pub torque_coeff: f32,
    /// Maximum rotor speed, rad/s; with `thrust_coeff` this sets the thrust-to-weight ratio.
    pub max_rotor_speed_rps: f32,
    /// First-order time constant of the rotor speed response, s.
    pub motor_time_constant_s: f32,
    /// Linear aerodynamic drag on the translational velocity, N / (m/s).
    pub linear_drag_ns_per_m: f32,
    /// Rotational drag on the body rates, N m / (rad/s).
    pub angular_drag_nms_per_rad: f32,
    /// Radius of the collision sphere around the centre (frame and props), m.
    pub collision_radius_m: f32,
}

impl Default for QuadParams {
    fn default() -> Self {
        QuadParams {
            mass_kg: 1.5,
            inertia_kgm2: [0.0213, 0.0213, 0.0380],
            arm_m: 0.225,
            thrust_coeff: 8.54858e-6,
            torque_coeff: 1.36777e-7,
            max_rotor_speed_rps: 940.0,
            motor_time_constant_s: 0.03,
            linear_drag_ns_per_m: 0.25,
            angular_drag_nms_per_rad: 0.003,
            collision_radius_m: 0.25,
        }
    }
}

/// Spin direction and position of each rotor, PX4 quad-X order: 1 front-right (CCW),
/// 2 rear-left (CCW), 3 front-left (CW), 4 rear-right (CW). Unit arm in body FRD.
const ROTORS: [(f32, f32, f32); 4] = [
    (core::f32::consts::FRAC_1_SQRT_2, core::f32::consts::FRAC_1_SQRT_2, 1.0),
    (-core::f32::consts::FRAC_1_SQRT_2, -core::f32::consts::FRAC_1_SQRT_2, 1.0),
    (core::f32::consts::FRAC_1_SQRT_2, -core::f32::consts::FRAC_1_SQRT_2, -1.0),
    (-core::f32::consts::FRAC_1_SQRT_2, core::f32::consts::FRAC_1_SQRT_2, -1.0),
];

impl QuadParams {
    /// Largest thrust one rotor makes, N.
    pub fn max_rotor_thrust_n(&self) -> f32 {
        self.thrust_coeff * self.max_rotor_speed_rps * self.max_rotor_speed_rps
    }

    /// Inertia tensor in the body frame, kg m^2.
    pub fn inertia(&self) -> Mat3 {
        Mat3::from_diagonal(Vec3::from(self.inertia_kgm2))
    }

    /// Mixer: collective thrust (N, along -z body) and body torques (N m, FRD) -> per-rotor
    /// thrusts (N), each clamped to [0, max]. When the rotors saturate, yaw torque is scaled
    /// down to the largest share that still fits (PX4's mixer gives up yaw before roll, pitch
    /// and thrust). An all-or-nothing cut would leave a yaw-rate error that needs full yaw
    /// torque with none at all, so the vehicle would keep spinning against its setpoint.
    pub fn mix(&self, thrust_n: f32, torque_nm: Vec3) -> [f32; 4] {
        let a = self.arm_m;
        let ratio = self.torque_coeff / self.thrust_coeff;
        // For rotor i: tau_x = -y_i a T_i, tau_y = x_i a T_i, tau_z = -s_i ratio T_i
        // (CCW rotor pushes the body CW about down => negative yaw about z-down when s=+1).
        // Solve each column independently: the layout is symmetric, so the inverse is the
        // transpose scaled by 1/4 of each row norm.
        let max = self.max_rotor_thrust_n();
        let mut base = [0.0f32; 4];
        let mut yaw = [0.0f32; 4];
        for (i, &(x, y, s)) in ROTORS.iter().enumerate() {
            base[i] = thrust_n / 4.0 + (-y * torque_nm.x / a + x * torque_nm.y / a) / (4.0 * 0.5);
            yaw[i] = -s * torque_nm.z / (4.0 * ratio);
        }
        // Largest k in [0, 1] with 0 <= base_i + k yaw_i <= max for every rotor whose base fits.
        let mut k = 1.0f32;
        for i in 0..4 {
            if !(0.0..=max).contains(&base[i]) || yaw[i] == 0.0 {
                continue;
            }
            let room = if yaw[i] > 0.0 { (max - base[i]) / yaw[i] } else { base[i] / -yaw[i] };
            k = k.min(room);
        }
        let k = k.clamp(0.0, 1.0);
        let mut out = [0.0f32; 4];
        for i in 0..4 {
            out[i] = (base[i] + k * yaw[i]).clamp(0.0, max);
        }
        out
    }

    /// Body-frame thrust (N, negative z) and torque (N m) produced by rotor speeds (rad/s).
    pub fn wrench(&self, rotor_speed_rps: &[f32; 4]) -> (f32, Vec3) {
        let mut thrust = 0.0;
        let mut torque = Vec3::ZERO;
        for (w, &(x, y, s)) in rotor_speed_rps.iter().zip(ROTORS.iter()) {
            let t = self.thrust_coeff * w * w;
            thrust += t;
            torque.x += -y * self.arm_m * t;
            torque.y += x * self.arm_m * t;
            torque.z += -s * self.torque_coeff * w * w;
        }
        (thrust, torque)
    }
}

/// Rotor speeds with first-order lag towards their commands.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Motors {
    /// Current rotor speeds, rad/s.
    pub speed_rps: [f32; 4],
}

impl Motors {
    /// Moves each rotor speed towards the speed that gives the commanded thrust (N) over `dt_s`.
    pub fn update(&mut self, params: &QuadParams, thrust_cmd_n: &[f32; 4], dt_s: f32) {
        let alpha = 1.0 - (-dt_s / params.motor_time_constant_s).exp();
        for (w, &t) in self.speed_rps.iter_mut().zip(thrust_cmd_n) {
            let target = (t.max(0.0) / params.thrust_coeff).sqrt().min(params.max_rotor_speed_rps);
            *w += alpha * (target - *w);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mixer_then_wrench_reproduces_the_commanded_thrust_and_torque() {
        let p = QuadParams::default();
        let cmd_t = 16.0;
        let cmd_tau = Vec3::new(0.1, -0.2, 0.03);
        let rotor = p.mix(cmd_t, cmd_tau);
        let speeds = rotor.map(|t| (t / p.thrust_coeff).sqrt());
        let (t, tau) = p.wrench(&speeds);
        assert!((t - cmd_t).abs() < 1e-3, "thrust {t}");
        assert!((tau - cmd_tau).length() < 1e-3, "torque {tau:?}");
    }

    #[test]
    fn a_saturating_yaw_demand_keeps_the_share_that_fits_with_its_sign() {
        // Hover thrust with a yaw torque that would push one rotor pair past its limit: the
        // mixer must still deliver yaw torque of the commanded sign (an all-or-nothing cut gave
        // zero, and the vehicle then spun against its yaw setpoint), and keep thrust and roll/pitch.
        let p = QuadParams::default();
        let hover = p.mass_kg * 9.81;
        for tau_z in [0.5f32, -0.5] {
            let rotor = p.mix(hover, Vec3::new(0.0, 0.0, tau_z));
            assert!(rotor.iter().all(|t| *t >= 0.0 && *t <= p.max_rotor_thrust_n() + 1e-4), "{rotor:?}");
            let (t, tau) = p.wrench(&rotor.map(|t| (t / p.thrust_coeff).sqrt()));
            assert!((t - hover).abs() < 1e-2, "thrust {t}");
            assert!(tau.z * tau_z > 0.0 && tau.z.abs() > 0.05 && tau.z.abs() <= tau_z.abs() + 1e-4, "yaw torque {} for {tau_z}", tau.z);
            assert!(tau.x.abs() < 1e-3 && tau.y.abs() < 1e-3, "roll/pitch {tau:?}");
        }
    }

    #[test]
    fn thrust_to_weight_is_about_two() {
        let p = QuadParams::default();
        let tw = 4.0 * p.max_rotor_thrust_n() / (p.mass_kg * 9.81);
        assert!(tw > 1.8 && tw < 2.5, "T/W {tw}");
    }
}
