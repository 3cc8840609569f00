//! Rigid axis-aligned walls: lines in 2D, planes in 3D.

use serde::{Deserialize, Serialize};

/// How a wall moves.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "mode")]
pub enum WallMode {
    /// Never moves.
    Fixed,
    /// Moves at a set velocity along its normal axis (m/s, positive = towards +axis).
    Moving {
        /// Velocity along the axis.
        velocity: f64,
    },
    /// Servo-controlled to hold a normal stress (Pa): each step the wall moves at
    /// v = a A (σ_target − σ) / (k_sum Δt) towards the grains, capped (see `step/servo.rs`).
    Servo {
        /// Target compressive stress on the wall.
        stress: f64,
    },
    /// Not there at all (a free surface).
    Absent,
}

/// Which end of its axis a wall closes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Side {
    /// At the low end: grains lie at larger coordinates, the wall pushes towards +axis.
    Lower,
    /// At the high end: the wall pushes towards −axis.
    Upper,
}

impl Side {
    /// +1 for a lower wall (its inward normal is +axis), −1 for an upper wall.
    #[inline]
    pub fn inward(self) -> f64 {
        match self {
            Side::Lower => 1.0,
            Side::Upper => -1.0,
        }
    }
}

/// One rigid wall and what it measured in the last step.
#[derive(Clone, Debug, PartialEq)]
pub struct Wall {
    /// Axis of the wall's normal (0 = x, 1 = y, 2 = z).
    pub axis: usize,
    /// Low or high end of that axis.
    pub side: Side,
    /// Coordinate of the wall along `axis` (m).
    pub position: f64,
    /// Velocity along `axis` (m/s).
    pub velocity: f64,
    /// How it moves.
    pub mode: WallMode,
    /// Coulomb friction with grains (0 = frictionless, the paper's walls).
    pub friction: f64,
    /// Sum of the normal forces grains exert on it in the last step (N, ≥ 0).
    pub force: f64,
    /// Sum of the normal stiffness of its contacts in the last step (N/m), for the servo.
    pub stiffness: f64,
    /// Number of grains touching it in the last step.
    pub contacts: usize,
}

impl Wall {
    /// A fixed frictionless wall.
    pub fn new(axis: usize, side: Side, position: f64) -> Self {
        Self {
            axis,
            side,
            position,
            velocity: 0.0,
            mode: WallMode::Fixed,
            friction: 0.0,
            force: 0.0,
            stiffness: 0.0,
            contacts: 0,
        }
    }

    /// Whether the wall takes part in contacts.
    #[inline]
    pub fn present(&self) -> bool {
        self.mode != WallMode::Absent
    }

    /// Gap between a grain surface and the wall: negative when they overlap.
    #[inline]
    pub fn gap(&self, coord: f64, radius: f64) -> f64 {
        (coord - self.position) * self.side.inward() - radius
    }
}
