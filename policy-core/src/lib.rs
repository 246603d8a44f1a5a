#![no_std]
#![doc = include_str!("../README.md")]
#![deny(missing_docs)]
#![forbid(unsafe_op_in_unsafe_fn)]

#[cfg(feature = "alloc")]
extern crate alloc;
#[cfg(feature = "std")]
extern crate std;

pub mod actions;
pub mod arm;
#[cfg(all(feature = "std", target_arch = "x86_64"))]
mod dot_x86;
pub mod dynamics;
pub mod fixed;
mod fixed_error;
pub mod header;
pub mod hull;
pub mod layout;
pub mod mlp;
#[cfg(all(feature = "std", target_arch = "x86_64"))]
mod mlp_x86;
pub mod model;
mod model_error;
pub mod network;
#[cfg(feature = "alloc")]
pub mod quantize;
pub mod query;
pub mod radius;
pub mod reward;
pub mod scene;
pub mod shapes;
pub mod state;
pub mod witness;
