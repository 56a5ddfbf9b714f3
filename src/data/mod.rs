//! The HDF5 file formats: the official problem and expert files (`official`,
//! spec-world §5) and our expert data in the same layout (`expert`, written
//! by `avoid gen`, read by training). Below the rollouts, so evaluation, the
//! planner and training read and write through one module.

pub mod expert;
pub mod official;
