#![no_std]
#![doc = include_str!("../README.md")]
#![deny(missing_docs)]
#![forbid(unsafe_op_in_unsafe_fn)]

#[cfg(feature = "alloc")]
extern crate alloc;
#[cfg(feature = "std")]
extern crate std;

pub mod actions;
pub mod arch;
pub mod arm;
#[cfg(feature = "calibrate")]
pub mod calibration;
pub mod dynamics;
pub mod fixed;
mod fixed_error;
mod fixed_scheme;
#[cfg(feature = "calibrate")]
pub mod generator;
pub mod header;
pub mod hull;
pub mod kernel_cfg;
pub mod layout;
pub mod mlp;
pub mod model;
mod model_error;
pub mod network;
#[cfg(feature = "alloc")]
pub mod quantize;
pub mod query;
pub mod radius;
pub mod reward;
#[cfg(feature = "calibrate")]
pub mod rng;
pub mod scene;
mod scene_error;
pub mod shapes;
pub mod state;
pub mod witness;
#[cfg(target_arch = "x86_64")]
mod x86;
