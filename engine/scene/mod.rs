//! Scenes: point clouds from real scans ([`pcd`]) and the distance field the MPC needs
//! ([`esdf`]).

pub mod esdf;
pub mod mesh;
pub mod occupancy;
pub mod pcd;
