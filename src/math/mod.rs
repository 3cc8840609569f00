//! The dimension vocabulary: everything that differs between 2D disks and 3D spheres.
//!
//! The physics is written once, generic over [`Dim`]; [`D2`] uses `glam::DVec2` with a scalar
//! angular velocity, [`D3`] uses `glam::DVec3` for both. Algorithms never ask "am I 2D?": they
//! ask this trait for a cross product, a grain volume or an axis.

use std::fmt::Debug;
use std::ops::{Add, AddAssign, Div, Mul, Neg, Sub, SubAssign};

use glam::{DVec2, DVec3};

mod dimension;
pub use dimension::{DimJob, Dimension};

/// Arithmetic shared by linear and angular vectors (and by `f64`, the 2D angular type).
pub trait VectorOps:
    Copy
    + Send
    + Sync
    + Debug
    + Default
    + PartialEq
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<f64, Output = Self>
    + Div<f64, Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + 'static
{
    /// The zero vector.
    const ZERO: Self;
    /// Euclidean dot product.
    fn dot(self, other: Self) -> f64;
    /// Squared length.
    #[inline]
    fn length_squared(self) -> f64 {
        self.dot(self)
    }
    /// Length.
    #[inline]
    fn length(self) -> f64 {
        self.length_squared().sqrt()
    }
    /// Every component finite (no NaN, no infinity).
    fn is_finite_all(self) -> bool;
    /// Component-wise absolute value times the component-wise sign of `of`:
    /// the building block of Cundall's local damping, `-c |F_k| sign(v_k)`.
    fn abs_signed_by(self, of: Self) -> Self;
}

impl VectorOps for f64 {
    const ZERO: Self = 0.0;
    #[inline]
    fn dot(self, other: Self) -> f64 {
        self * other
    }
    #[inline]
    fn is_finite_all(self) -> bool {
        self.is_finite()
    }
    #[inline]
    fn abs_signed_by(self, of: Self) -> Self {
        sign_or_zero(of) * self.abs()
    }
}

impl VectorOps for DVec2 {
    const ZERO: Self = DVec2::ZERO;
    #[inline]
    fn dot(self, other: Self) -> f64 {
        DVec2::dot(self, other)
    }
    #[inline]
    fn is_finite_all(self) -> bool {
        self.is_finite()
    }
    #[inline]
    fn abs_signed_by(self, of: Self) -> Self {
        DVec2::new(
            sign_or_zero(of.x) * self.x.abs(),
            sign_or_zero(of.y) * self.y.abs(),
        )
    }
}

impl VectorOps for DVec3 {
    const ZERO: Self = DVec3::ZERO;
    #[inline]
    fn dot(self, other: Self) -> f64 {
        DVec3::dot(self, other)
    }
    #[inline]
    fn is_finite_all(self) -> bool {
        self.is_finite()
    }
    #[inline]
    fn abs_signed_by(self, of: Self) -> Self {
        DVec3::new(
            sign_or_zero(of.x) * self.x.abs(),
            sign_or_zero(of.y) * self.y.abs(),
            sign_or_zero(of.z) * self.z.abs(),
        )
    }
}

/// `signum` that is 0 at 0 (so a grain at rest gets no damping force).
#[inline]
fn sign_or_zero(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// A spatial dimension: its vector types and the few operations whose form depends on it.
///
/// The vertical axis is the last one: `y` in 2D, `z` in 3D (gravity points along `-VERTICAL`).
pub trait Dim: Copy + Send + Sync + Debug + Default + 'static {
    /// 2 or 3.
    const DIM: usize;
    /// Index of the vertical axis (gravity acts along its negative direction).
    const VERTICAL: usize = Self::DIM - 1;
    /// A short name for messages and recordings: `"2d"` or `"3d"`.
    const NAME: &'static str;
    /// Positions, velocities and forces.
    type Vector: VectorOps;
    /// Angular velocity and torque: `f64` about the out-of-plane axis in 2D, a vector in 3D.
    type Angular: VectorOps;

    /// `a × b` (a scalar in 2D: the out-of-plane component).
    fn cross(a: Self::Vector, b: Self::Vector) -> Self::Angular;
    /// `ω × r`: the velocity of a point at offset `r` on a body spinning at `ω`.
    fn ang_cross(w: Self::Angular, r: Self::Vector) -> Self::Vector;
    /// Component `axis` of `v`.
    fn get(v: Self::Vector, axis: usize) -> f64;
    /// Set component `axis` of `v`.
    fn set(v: &mut Self::Vector, axis: usize, value: f64);
    /// A vector with every component `value`.
    fn splat(value: f64) -> Self::Vector;
    /// The unit vector along `axis`.
    fn unit(axis: usize) -> Self::Vector {
        let mut v = Self::Vector::ZERO;
        Self::set(&mut v, axis, 1.0);
        v
    }
    /// Build from `[x, y, z]` (`z` ignored in 2D).
    fn from_xyz(p: [f64; 3]) -> Self::Vector;
    /// As `[x, y, z]` (`z = 0` in 2D).
    fn to_xyz(v: Self::Vector) -> [f64; 3];
    /// Component-wise minimum and maximum.
    fn min(a: Self::Vector, b: Self::Vector) -> Self::Vector;
    /// Component-wise maximum.
    fn max(a: Self::Vector, b: Self::Vector) -> Self::Vector;
    /// Volume of a grain of radius `r`: disk area × 1 m thickness in 2D, sphere volume in 3D.
    fn grain_volume(r: f64) -> f64;
    /// Moment of inertia divided by `m R²`: ½ for a disk, ⅖ for a sphere.
    const INERTIA_FACTOR: f64;
    /// The "area" of a wall of extent `lengths` (the other axes' box lengths): in 2D a length
    /// times the unit thickness.
    fn cross_section(box_lengths: Self::Vector, normal_axis: usize) -> f64 {
        (0..Self::DIM)
            .filter(|&a| a != normal_axis)
            .map(|a| Self::get(box_lengths, a))
            .product()
    }
    /// An angular vector as `[x, y, z]` (2D: `[0, 0, ω]`).
    fn ang_to_xyz(w: Self::Angular) -> [f64; 3];
    /// An angular vector from `[x, y, z]` (2D: the z component).
    fn ang_from_xyz(w: [f64; 3]) -> Self::Angular;
    /// Product of all components (the box volume; an area × 1 m in 2D).
    fn product(v: Self::Vector) -> f64 {
        (0..Self::DIM).map(|a| Self::get(v, a)).product()
    }
}

/// Two dimensions: disks of unit thickness in the x–y plane, gravity along −y.
#[derive(Clone, Copy, Debug, Default)]
pub struct D2;

/// Three dimensions: spheres, gravity along −z.
#[derive(Clone, Copy, Debug, Default)]
pub struct D3;

impl Dim for D2 {
    const DIM: usize = 2;
    const NAME: &'static str = "2d";
    type Vector = DVec2;
    type Angular = f64;
    const INERTIA_FACTOR: f64 = 0.5;

    #[inline]
    fn cross(a: DVec2, b: DVec2) -> f64 {
        a.x * b.y - a.y * b.x
    }
    #[inline]
    fn ang_cross(w: f64, r: DVec2) -> DVec2 {
        DVec2::new(-w * r.y, w * r.x)
    }
    #[inline]
    fn get(v: DVec2, axis: usize) -> f64 {
        v[axis]
    }
    #[inline]
    fn set(v: &mut DVec2, axis: usize, value: f64) {
        v[axis] = value;
    }
    #[inline]
    fn splat(value: f64) -> DVec2 {
        DVec2::splat(value)
    }
    #[inline]
    fn from_xyz(p: [f64; 3]) -> DVec2 {
        DVec2::new(p[0], p[1])
    }
    #[inline]
    fn to_xyz(v: DVec2) -> [f64; 3] {
        [v.x, v.y, 0.0]
    }
    #[inline]
    fn min(a: DVec2, b: DVec2) -> DVec2 {
        a.min(b)
    }
    #[inline]
    fn max(a: DVec2, b: DVec2) -> DVec2 {
        a.max(b)
    }
    #[inline]
    fn grain_volume(r: f64) -> f64 {
        std::f64::consts::PI * r * r
    }
    fn ang_to_xyz(w: f64) -> [f64; 3] {
        [0.0, 0.0, w]
    }
    fn ang_from_xyz(w: [f64; 3]) -> f64 {
        w[2]
    }
}

impl Dim for D3 {
    const DIM: usize = 3;
    const NAME: &'static str = "3d";
    type Vector = DVec3;
    type Angular = DVec3;
    const INERTIA_FACTOR: f64 = 0.4;

    #[inline]
    fn cross(a: DVec3, b: DVec3) -> DVec3 {
        a.cross(b)
    }
    #[inline]
    fn ang_cross(w: DVec3, r: DVec3) -> DVec3 {
        w.cross(r)
    }
    #[inline]
    fn get(v: DVec3, axis: usize) -> f64 {
        v[axis]
    }
    #[inline]
    fn set(v: &mut DVec3, axis: usize, value: f64) {
        v[axis] = value;
    }
    #[inline]
    fn splat(value: f64) -> DVec3 {
        DVec3::splat(value)
    }
    #[inline]
    fn from_xyz(p: [f64; 3]) -> DVec3 {
        DVec3::from_array(p)
    }
    #[inline]
    fn to_xyz(v: DVec3) -> [f64; 3] {
        v.to_array()
    }
    #[inline]
    fn min(a: DVec3, b: DVec3) -> DVec3 {
        a.min(b)
    }
    #[inline]
    fn max(a: DVec3, b: DVec3) -> DVec3 {
        a.max(b)
    }
    #[inline]
    fn grain_volume(r: f64) -> f64 {
        4.0 / 3.0 * std::f64::consts::PI * r * r * r
    }
    fn ang_to_xyz(w: DVec3) -> [f64; 3] {
        w.to_array()
    }
    fn ang_from_xyz(w: [f64; 3]) -> DVec3 {
        DVec3::from_array(w)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cross_products_agree_with_the_right_hand_rule() {
        assert_eq!(D2::cross(DVec2::X, DVec2::Y), 1.0);
        assert_eq!(D3::cross(DVec3::X, DVec3::Y), DVec3::Z);
        // ω × r for a spin about +z moves +x towards +y.
        assert_eq!(D2::ang_cross(1.0, DVec2::X), DVec2::Y);
        assert_eq!(D3::ang_cross(DVec3::Z, DVec3::X), DVec3::Y);
    }

    #[test]
    fn grain_volumes() {
        assert!((D2::grain_volume(1.0) - std::f64::consts::PI).abs() < 1e-15);
        assert!((D3::grain_volume(1.0) - 4.18879020478639).abs() < 1e-12);
        assert_eq!(D2::cross_section(DVec2::new(2.0, 3.0), 1), 2.0);
        assert_eq!(D3::cross_section(DVec3::new(2.0, 3.0, 5.0), 2), 6.0);
    }
}
