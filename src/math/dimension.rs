//! The one place where a run's dimension, a number in the scene file, becomes a type.
//!
//! Everything below the entry points is generic over [`Dim`]; everything above them holds a
//! [`Dimension`] value. [`Dimension::dispatch`] is the only `match` between the two: a caller
//! packs its arguments into a [`DimJob`] and gets back what the job's generic `run` returns.

use super::{D2, D3, Dim};

/// A scene's dimension: 2D disks or 3D spheres.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Dimension {
    /// Disks in a plane ([`D2`]).
    Two,
    /// Spheres in space ([`D3`]).
    Three,
}

/// Work generic over the dimension, run by [`Dimension::dispatch`] with the matching type.
pub trait DimJob {
    /// What the job returns.
    type Output;
    /// Run the job with `D` = [`D2`] or [`D3`].
    fn run<D: Dim>(self) -> Self::Output;
}

impl Dimension {
    /// The dimension for the scene file's `dim` (2 or 3), if valid.
    pub fn from_number(dim: u8) -> Option<Self> {
        match dim {
            2 => Some(Dimension::Two),
            3 => Some(Dimension::Three),
            _ => None,
        }
    }

    /// 2 or 3.
    pub fn number(self) -> usize {
        match self {
            Dimension::Two => D2::DIM,
            Dimension::Three => D3::DIM,
        }
    }

    /// The mean grain volume (area in 2D, a unit thickness) for radii uniform in
    /// `[r_min, r_max]`: with V(r) = V(1) rᵈ, E[V] = V(1) (r_maxᵈ⁺¹ − r_minᵈ⁺¹) / ((d + 1)(r_max − r_min)),
    /// and V(r_min) for a single size.
    pub fn mean_grain_volume(self, r_min: f64, r_max: f64) -> f64 {
        struct MeanVolume(f64, f64);
        impl DimJob for MeanVolume {
            type Output = f64;
            fn run<D: Dim>(self) -> f64 {
                let MeanVolume(lo, hi) = self;
                if hi == lo {
                    return D::grain_volume(lo);
                }
                let d = D::DIM as i32;
                D::grain_volume(1.0) * (hi.powi(d + 1) - lo.powi(d + 1))
                    / (f64::from(d + 1) * (hi - lo))
            }
        }
        self.dispatch(MeanVolume(r_min, r_max))
    }

    /// Run `job` with the type of this dimension.
    pub fn dispatch<J: DimJob>(self, job: J) -> J::Output {
        match self {
            Dimension::Two => job.run::<D2>(),
            Dimension::Three => job.run::<D3>(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Number;
    impl DimJob for Number {
        type Output = usize;
        fn run<D: Dim>(self) -> usize {
            D::DIM
        }
    }

    #[test]
    fn dispatch_runs_the_job_with_the_matching_type() {
        for (n, d) in [(2, Dimension::Two), (3, Dimension::Three)] {
            assert_eq!(Dimension::from_number(n), Some(d));
            assert_eq!(d.dispatch(Number), usize::from(n));
            assert_eq!(d.number(), usize::from(n));
        }
        assert_eq!(Dimension::from_number(4), None);
    }

    #[test]
    fn mean_grain_volume_is_the_average_over_uniform_radii() {
        use std::f64::consts::PI;
        // 2D: E[π r²] over r in [1, 2] = π 7/3; 3D: E[4/3 π r³] = 4/3 π 15/4 = 5 π.
        let m2 = Dimension::Two.mean_grain_volume(1.0, 2.0);
        let m3 = Dimension::Three.mean_grain_volume(1.0, 2.0);
        assert!((m2 - PI * 7.0 / 3.0).abs() < 1e-12, "{m2}");
        assert!((m3 - 5.0 * PI).abs() < 1e-12, "{m3}");
        assert!((Dimension::Three.mean_grain_volume(2.0, 2.0) - 32.0 / 3.0 * PI).abs() < 1e-12);
    }
}
