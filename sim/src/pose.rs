//! Rigid poses and the paper's Euler angles.
//!
//! The paper reports attitudes as three angles (φ, θ, ψ). Its Fig. 11 numbers fit the
//! intrinsic x-y-z sequence, R = Rx(φ) · Ry(θ) · Rz(ψ), which is also MuJoCo's default
//! `euler` convention (`eulerseq="xyz"`): with it, the end-effector of Fig. 11 ends 0.93 m
//! along the target's own x axis. Every Euler angle in this project uses that sequence.

use crate::{Result, SimError};
use nalgebra::{Matrix3, Rotation3, Unit, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// A position (m) and an orientation in the world frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    pub position: Vector3<f64>,
    pub rotation: UnitQuaternion<f64>,
}

impl Default for Pose {
    fn default() -> Self {
        Self {
            position: Vector3::zeros(),
            rotation: UnitQuaternion::identity(),
        }
    }
}

/// R = Rx(φ) · Ry(θ) · Rz(ψ), angles in radians.
pub fn rotation_from_euler_xyz(phi: f64, theta: f64, psi: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::x_axis(), phi)
        * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), theta)
        * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), psi)
}

/// The inverse of [`rotation_from_euler_xyz`]: (φ, θ, ψ) with θ in [−π/2, π/2].
pub fn euler_xyz_from_rotation(rotation: &UnitQuaternion<f64>) -> [f64; 3] {
    let m = rotation.to_rotation_matrix().into_inner();
    let theta = m[(0, 2)].clamp(-1.0, 1.0).asin();
    let phi = (-m[(1, 2)]).atan2(m[(2, 2)]);
    let psi = (-m[(0, 1)]).atan2(m[(0, 0)]);
    [phi, theta, psi]
}

/// A rotation from a MuJoCo row-major 3×3 matrix (`xmat`, `site_xmat`).
pub fn rotation_from_mujoco_mat(mat: &[f64; 9]) -> UnitQuaternion<f64> {
    let m = Matrix3::from_row_slice(mat);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&m))
}

/// A rotation from a MuJoCo quaternion (w, x, y, z).
pub fn rotation_from_mujoco_quat(quat: &[f64; 4]) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        quat[0], quat[1], quat[2], quat[3],
    ))
}

/// A MuJoCo quaternion (w, x, y, z).
pub fn mujoco_quat(rotation: &UnitQuaternion<f64>) -> [f64; 4] {
    let q = rotation.quaternion();
    [q.w, q.i, q.j, q.k]
}

/// The rotation whose columns are the given x and z axes (y = z × x); both must be unit and
/// orthogonal.
pub fn rotation_from_x_z(x: Vector3<f64>, z: Vector3<f64>) -> UnitQuaternion<f64> {
    let y = z.cross(&x);
    let m = Matrix3::from_columns(&[x, y, z]);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&m))
}

/// The angle (rad) of the rotation that takes `a` to `b`.
pub fn angle_between(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
    a.angle_to(b)
}

impl Pose {
    pub fn new(position: Vector3<f64>, rotation: UnitQuaternion<f64>) -> Self {
        Self { position, rotation }
    }

    /// A pose from x, y, z (m) and the paper's Euler angles (rad).
    pub fn from_xyz_euler(values: [f64; 6]) -> Result<Self> {
        if let Some(bad) = values.iter().find(|v| !v.is_finite()) {
            return Err(SimError::InvalidPose(format!("value {bad} is not finite")));
        }
        let [x, y, z, phi, theta, psi] = values;
        Ok(Self::new(
            Vector3::new(x, y, z),
            rotation_from_euler_xyz(phi, theta, psi),
        ))
    }

    /// Parses `x,y,z,roll,pitch,yaw` (metres, radians), as the CLI accepts it.
    pub fn parse(text: &str) -> Result<Self> {
        let parts: Vec<&str> = text.split(',').map(str::trim).collect();
        if parts.len() != 6 {
            return Err(SimError::InvalidPose(format!(
                "`{text}` has {} values; expected six: x,y,z,roll,pitch,yaw",
                parts.len()
            )));
        }
        let mut values = [0.0; 6];
        for (slot, part) in values.iter_mut().zip(&parts) {
            *slot = part.parse::<f64>().map_err(|_| {
                SimError::InvalidPose(format!("`{part}` in `{text}` is not a number"))
            })?;
        }
        Self::from_xyz_euler(values)
    }

    /// (x, y, z, φ, θ, ψ), as the paper writes Ω.
    pub fn to_xyz_euler(&self) -> [f64; 6] {
        let [phi, theta, psi] = euler_xyz_from_rotation(&self.rotation);
        [
            self.position.x,
            self.position.y,
            self.position.z,
            phi,
            theta,
            psi,
        ]
    }

    /// This pose followed by `local`, expressed in this pose's frame.
    pub fn compose(&self, local: &Pose) -> Pose {
        Pose::new(
            self.position + self.rotation * local.position,
            self.rotation * local.rotation,
        )
    }

    pub fn inverse(&self) -> Pose {
        let rotation = self.rotation.inverse();
        Pose::new(-(rotation * self.position), rotation)
    }

    /// A point given in this pose's frame, in the world frame.
    pub fn transform_point(&self, local: &Vector3<f64>) -> Vector3<f64> {
        self.position + self.rotation * local
    }

    /// A direction given in this pose's frame, in the world frame.
    pub fn transform_vector(&self, local: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * local
    }

    /// The world direction of a local unit axis.
    pub fn axis(&self, local: &Unit<Vector3<f64>>) -> Vector3<f64> {
        self.rotation * local.into_inner()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn euler_round_trip_and_fig11_reading() {
        let rotation = rotation_from_euler_xyz(3.053, 1.240, -1.199);
        let [phi, theta, psi] = euler_xyz_from_rotation(&rotation);
        assert!(
            (phi - 3.053).abs() < 1e-9
                && (theta - 1.240).abs() < 1e-9
                && (psi + 1.199).abs() < 1e-9
        );
        // Fig. 11: the end-effector ends at [-1.906, -0.083, 1.1418] for a target at [-2, -1, 1];
        // in the target's frame that offset lies along its x axis.
        let offset = Vector3::new(-1.906 + 2.0, -0.083 + 1.0, 1.1418 - 1.0);
        let local = rotation.inverse() * offset;
        assert!(
            local.x > 0.9 && local.y.abs() < 0.15 && local.z.abs() < 0.05,
            "{local:?}"
        );
    }

    #[test]
    fn parse_rejects_bad_input() {
        assert!(Pose::parse("1,2,3").is_err());
        assert!(Pose::parse("1,2,3,a,0,0").is_err());
        assert!(Pose::parse("1,2,3,NaN,0,0").is_err());
        let pose = Pose::parse("-2,-1,1,3.053,1.240,-1.199").expect("valid pose");
        assert!((pose.to_xyz_euler()[4] - 1.240).abs() < 1e-9);
    }

    #[test]
    fn compose_and_inverse() {
        let a = Pose::from_xyz_euler([1.0, 2.0, 3.0, 0.3, -0.2, 1.1]).expect("pose");
        let identity = a.compose(&a.inverse());
        assert!(identity.position.norm() < 1e-12 && identity.rotation.angle() < 1e-12);
    }
}
