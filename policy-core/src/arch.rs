//! The paper network's shape: 8 inputs (the state of a two-obstacle scene), two hidden layers
//! of 150, one Q-value per action. Stated here once, below every module that is built for it
//! (the Cortex-M kernels, the network dispatch); `network` re-exports it.

use crate::actions::ACTION_COUNT;
use crate::state::state_len;

/// Inputs of the paper network: the state of a scene with two obstacles (robot, goal and
/// obstacle centres, as `state::assemble` lays them out).
pub const INPUTS: usize = state_len(2);
/// Units of each of the paper network's two hidden layers.
pub const HIDDEN: usize = 150;
/// Outputs of the paper network: one Q-value per action.
pub const OUTPUTS: usize = ACTION_COUNT;
/// Layer widths of the paper network, input first.
pub const ARCH: [usize; 4] = [INPUTS, HIDDEN, HIDDEN, OUTPUTS];
