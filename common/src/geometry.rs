//! Planar poses in the world frame (metres, radians) and their composition.

use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// A planar pose in the world frame: position in metres and heading in radians from +x to +y.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose2 {
    /// Position along x, metres.
    pub x_m: f64,
    /// Position along y, metres.
    pub y_m: f64,
    /// Heading, radians in (−π, π].
    pub heading_rad: f64,
}

/// A motion expressed in the frame of the pose it starts from: forward, left and turn.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct RelativeMotion {
    /// Displacement along the starting heading, metres.
    pub forward_m: f64,
    /// Displacement to the left of the starting heading, metres.
    pub left_m: f64,
    /// Change of heading, radians (positive turns from +x towards +y).
    pub turn_rad: f64,
}

impl Pose2 {
    /// Builds a pose; the heading is wrapped into (−π, π].
    pub fn new(x_m: f64, y_m: f64, heading_rad: f64) -> Self {
        Self {
            x_m,
            y_m,
            heading_rad: wrap_angle(heading_rad),
        }
    }

    /// The pose reached by applying `motion` (expressed in this pose's frame): translate first,
    /// then turn.
    pub fn compose(self, motion: RelativeMotion) -> Self {
        let (s, c) = self.heading_rad.sin_cos();
        Self::new(
            self.x_m + c * motion.forward_m - s * motion.left_m,
            self.y_m + s * motion.forward_m + c * motion.left_m,
            self.heading_rad + motion.turn_rad,
        )
    }

    /// The motion that takes `self` to `other`, in `self`'s frame.
    pub fn motion_to(self, other: Pose2) -> RelativeMotion {
        let dx = other.x_m - self.x_m;
        let dy = other.y_m - self.y_m;
        let (s, c) = self.heading_rad.sin_cos();
        RelativeMotion {
            forward_m: c * dx + s * dy,
            left_m: -s * dx + c * dy,
            turn_rad: wrap_angle(other.heading_rad - self.heading_rad),
        }
    }

    /// Euclidean distance between the two positions, metres.
    pub fn distance_m(self, other: Pose2) -> f64 {
        (self.x_m - other.x_m).hypot(self.y_m - other.y_m)
    }
}

/// Wraps an angle into (−π, π].
pub fn wrap_angle(angle_rad: f64) -> f64 {
    let mut a = angle_rad % (2.0 * PI);
    if a <= -PI {
        a += 2.0 * PI;
    } else if a > PI {
        a -= 2.0 * PI;
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn compose_then_motion_to_round_trips() {
        let a = Pose2::new(1.0, 2.0, 0.7);
        let m = RelativeMotion {
            forward_m: 0.25,
            left_m: -0.02,
            turn_rad: -0.19,
        };
        let b = a.compose(m);
        let back = a.motion_to(b);
        assert!((back.forward_m - m.forward_m).abs() < 1e-12);
        assert!((back.left_m - m.left_m).abs() < 1e-12);
        assert!((back.turn_rad - m.turn_rad).abs() < 1e-12);
    }

    #[test]
    fn wrap_angle_range() {
        for k in -20..20 {
            let a = wrap_angle(f64::from(k) * 0.9);
            assert!(a > -PI - 1e-12 && a <= PI + 1e-12);
        }
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
    }
}
