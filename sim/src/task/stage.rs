//! The two stages of §4.1: the approach, with the hand held open, and the enclosing of the
//! fingers, which begins once the grasp centre is near g in position and attitude.

use serde::{Deserialize, Serialize};

/// The two stages of §4.1.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Stage {
    Approach,
    Enclose,
}
