//! Measurements of a packing, as pure functions over slices, generic over [`Dim`].
//!
//! - [`porosity`]: porosity of a measurement circle (sphere) and of the wall box;
//! - [`coordination`](mod@coordination): global and local coordination, with and without rattlers;
//! - [`stress`]: the contact (Love–Weber) stress tensor and the stress ratio K0;
//! - [`fabric`]: fabric tensor and the 2D Rothenburg–Bathurst anisotropies;
//! - [`histogram`](mod@histogram): fixed-width histograms of sizes and forces;
//! - [`strain`]: the per-grain finite strain since dissolution began, total and non-affine
//!   (relative to the packing's homogeneous deformation), and its maps;
//! - [`bands`]: shear bands on the per-grain strain (every band and set, 2D lines, 3D planes,
//!   cones, pyramids) and the band and wedge regions;
//! - [`scalars`]: mass loss, unbalanced-force ratio, inertial number.
//!
//! Conventions: compression positive for stress; extension positive for strain, with
//! tensorial shear components (`εxy = γ/2`); angles in degrees from the horizontal `+x`;
//! the vertical is `D::VERTICAL`. Each function runs in O(N) or O(N log N).
//!
//! [`Dim`]: crate::math::Dim

pub mod bands;
mod cells;
pub mod coordination;
pub mod fabric;
pub mod histogram;
pub mod porosity;
pub mod scalars;
pub mod strain;
pub mod stress;

pub use bands::{Band, BandOptions, BandReport, BandShape, find_bands, localisation_index};
pub use coordination::{Coordination, contacts_per_grain, coordination, region_coordination};
pub use fabric::{Fabric2, deviatoric_anisotropy_3d, fabric_2d, fabric_tensor};
pub use histogram::{Histogram, histogram};
pub use porosity::{
    box_porosity, circle_overlap_area, grain_region_overlap, region_porosity, sphere_overlap_volume,
};
pub use scalars::{
    agitation_number, contact_force_magnitude, inertial_number, mass_loss, unbalanced_force_ratio,
    wall_normal_force,
};
pub use strain::{
    GrainStrains, SLICES_3D, STRAIN_FIT_DIAMETERS_2D, STRAIN_FIT_DIAMETERS_3D, StrainGrid, box_map,
    grain_max_shear, grain_shear, grain_strains, green_lagrange, homogeneous_map, max_shear_3d,
    max_shear_strain, non_affine_tensors, shear_measure, strain_field, strain_field_of,
    strain_fit_diameters, strain_slice_of, strain_slices, strain_tensors,
};
pub use stress::{
    Tensor3, contact_stress, force_on_j, mean_stress, stress_ratio_from_tensor, symmetric,
};
