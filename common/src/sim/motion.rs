//! Agent actions and their execution: nominal or ANS-noisy motion, collision against the plan's
//! configuration space, and sliding along walls (habitat's `ALLOW_SLIDING`).

use super::noise::ActionModels;
use crate::geometry::{Pose2, RelativeMotion, wrap_angle};
use crate::grid::{Cell, Grid};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Nominal forward step, metres (habitat `FORWARD_STEP_SIZE`).
pub const FORWARD_STEP_M: f64 = 0.25;
/// Nominal turn, degrees (habitat `TURN_ANGLE`).
pub const TURN_STEP_DEG: f64 = 10.0;
/// Collision checks are made every this many metres along a move.
const SUBSTEP_M: f64 = 0.01;

/// The three environment actions, numbered as the official code does (0 left, 1 right, 2 forward).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Action {
    /// Turn left (counter-clockwise, +heading) by about 10°.
    TurnLeft = 0,
    /// Turn right (clockwise, −heading) by about 10°.
    TurnRight = 1,
    /// Move forward about 0.25 m.
    Forward = 2,
}

impl Action {
    /// All actions, in index order.
    pub const ALL: [Action; 3] = [Action::TurnLeft, Action::TurnRight, Action::Forward];

    /// The action with this index, if any.
    pub fn from_index(i: u32) -> Option<Action> {
        Self::ALL.get(i as usize).copied()
    }

    /// Index of the action (0 left, 1 right, 2 forward).
    pub fn index(self) -> u32 {
        self as u32
    }
}

/// The motion an action commands, in the agent's frame: nominal when `noise` is `None`, else one
/// ANS actuation sample applied as Neural-SLAM's `_noisy_action_impl` does: translate √(dx²+dy²)
/// along the heading rotated by atan2(−dy, dx) (i.e. `left = −dy`), then turn by −dθ.
pub fn commanded_motion(action: Action, noise: Option<&ActionModels>, rng: &mut impl Rng) -> RelativeMotion {
    match noise {
        None => match action {
            Action::Forward => RelativeMotion {
                forward_m: FORWARD_STEP_M,
                ..RelativeMotion::default()
            },
            Action::TurnLeft => RelativeMotion {
                turn_rad: TURN_STEP_DEG.to_radians(),
                ..RelativeMotion::default()
            },
            Action::TurnRight => RelativeMotion {
                turn_rad: -TURN_STEP_DEG.to_radians(),
                ..RelativeMotion::default()
            },
        },
        Some(models) => {
            let model = match action {
                Action::Forward => &models.forward,
                Action::TurnLeft => &models.left,
                Action::TurnRight => &models.right,
            };
            let s = model.sample(rng);
            RelativeMotion {
                forward_m: s[0],
                left_m: -s[1],
                turn_rad: wrap_angle(-s[2].to_radians()),
            }
        }
    }
}

/// True when the agent's centre may stand at `(x_m, y_m)` on the navigable grid.
#[inline]
pub fn can_stand(navigable: &Grid<bool>, x_m: f64, y_m: f64) -> bool {
    navigable.is_set(Cell::from_metres(x_m, y_m))
}

/// Executes `motion` from `pose`: the translation in 1 cm sub-steps, each blocked sub-step
/// replaced by its larger still-free axis component (sliding), then the turn.
/// Returns the new pose and whether any sub-step was blocked.
pub fn execute(navigable: &Grid<bool>, pose: Pose2, motion: RelativeMotion) -> (Pose2, bool) {
    let (s, c) = pose.heading_rad.sin_cos();
    let dx = c * motion.forward_m - s * motion.left_m;
    let dy = s * motion.forward_m + c * motion.left_m;
    let length = dx.hypot(dy);
    let n = (length / SUBSTEP_M).ceil().max(1.0) as usize;
    let (sx, sy) = (dx / n as f64, dy / n as f64);
    let (mut x, mut y) = (pose.x_m, pose.y_m);
    let mut collided = false;
    for _ in 0..n {
        if can_stand(navigable, x + sx, y + sy) {
            x += sx;
            y += sy;
            continue;
        }
        collided = true;
        let along_x = can_stand(navigable, x + sx, y);
        let along_y = can_stand(navigable, x, y + sy);
        match (along_x, along_y) {
            (true, true) if sx.abs() >= sy.abs() => x += sx,
            (true, true) => y += sy,
            (true, false) => x += sx,
            (false, true) => y += sy,
            (false, false) => break,
        }
    }
    (Pose2::new(x, y, pose.heading_rad + motion.turn_rad), collided)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::CELL_SIZE_M;

    #[test]
    fn free_move_is_exact() {
        let nav = Grid::filled(100, 100, true);
        let start = Pose2::new(2.0, 2.0, 0.3);
        let m = RelativeMotion {
            forward_m: 0.25,
            left_m: 0.0,
            turn_rad: 0.0,
        };
        let (end, collided) = execute(&nav, start, m);
        assert!(!collided);
        assert!((end.distance_m(start) - 0.25).abs() < 1e-9);
    }

    #[test]
    fn blocked_move_stops_at_wall() {
        // Wall at column 50 and beyond.
        let nav = Grid::from_vec(100, 100, (0..10_000).map(|i| i % 100 < 50).collect()).expect("shape");
        let start = Pose2::new(49.0 * CELL_SIZE_M, 2.0, 0.0);
        let (end, collided) = execute(&nav, start, RelativeMotion { forward_m: 0.25, ..Default::default() });
        assert!(collided);
        assert!(end.x_m < 50.0 * CELL_SIZE_M && end.x_m > 49.7 * CELL_SIZE_M, "{end:?}");
    }
}
