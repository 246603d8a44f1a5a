//! Why a scene is not a valid scene ([`crate::scene::SceneSpec::validate`] and the shape
//! constructors).

/// Largest side length of a map, metres.
pub const MAX_MAP_EXTENT: f32 = 1e6;

/// Which part of a scene a [`SceneError`] refers to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum ScenePart {
    /// The map bounds.
    Bounds,
    /// The goal disk.
    Goal,
    /// Obstacle with this index.
    Obstacle(usize),
    /// Piece `piece` of stitched obstacle `obstacle`.
    Piece {
        /// Obstacle index.
        obstacle: usize,
        /// Piece index within the obstacle.
        piece: usize,
    },
}

/// Errors from constructing or validating scene geometry.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum SceneError {
    /// A coordinate or length is NaN or infinite.
    NonFinite {
        /// Where the value lives.
        part: ScenePart,
        /// Field name within that part.
        field: &'static str,
    },
    /// A radius or half extent is not strictly positive.
    InvalidRadius {
        /// Where the value lives.
        part: ScenePart,
        /// The offending value.
        value: f32,
    },
    /// A q-rectangle exponent is odd or smaller than 2.
    InvalidExponent {
        /// Where the value lives.
        part: ScenePart,
        /// The offending exponent.
        q: u8,
    },
    /// A stitched obstacle has no pieces.
    EmptyObstacle {
        /// Obstacle index.
        obstacle: usize,
    },
    /// `lo < hi` does not hold on some axis.
    InvalidBounds,
    /// The goal centre lies outside the map bounds.
    GoalOutOfBounds,
    /// The map is wider or taller than [`MAX_MAP_EXTENT`] metres (its normalisation and
    /// the learned values would lose all precision).
    MapTooLarge {
        /// The larger of the two side lengths (may be infinite after overflow).
        extent: f32,
    },
    /// An obstacle lies entirely outside the map, where nothing can reach it.
    ObstacleOutsideMap {
        /// Obstacle index.
        obstacle: usize,
    },
    /// Two obstacles overlap or are identical (the state would name one shape twice).
    ObstaclesOverlap {
        /// The first obstacle's index.
        first: usize,
        /// The second obstacle's index.
        second: usize,
    },
    /// The requested minimum separation is negative or not finite.
    InvalidMinSeparation {
        /// The offending value.
        value: f32,
    },
    /// Assumption 1 fails: goal and obstacle are closer than the required separation.
    SeparationViolated {
        /// Obstacle index.
        obstacle: usize,
        /// Computed (lower bound of the) goal/obstacle distance; negative if they overlap.
        distance: f32,
        /// The required minimum separation `L_min`.
        required: f32,
    },
    /// A [`crate::scene::SceneSpec`] holds a different number of obstacles than the [`crate::scene::Scene`] type.
    ObstacleCountMismatch {
        /// Obstacle count of the target scene type.
        expected: usize,
        /// Obstacle count found in the spec.
        found: usize,
    },
}

impl core::fmt::Display for SceneError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::NonFinite { part, field } => write!(f, "{part:?}: `{field}` is not finite"),
            Self::InvalidRadius { part, value } => {
                write!(f, "{part:?}: radius/half extent {value} must be > 0")
            }
            Self::InvalidExponent { part, q } => {
                write!(f, "{part:?}: exponent q = {q} must be an even integer >= 2")
            }
            Self::EmptyObstacle { obstacle } => {
                write!(f, "stitched obstacle {obstacle} has no pieces")
            }
            Self::InvalidBounds => write!(f, "map bounds need lo < hi on both axes"),
            Self::GoalOutOfBounds => write!(f, "goal centre lies outside the map bounds"),
            Self::MapTooLarge { extent } => write!(
                f,
                "map side {extent} m exceeds the largest supported {MAX_MAP_EXTENT} m"
            ),
            Self::ObstacleOutsideMap { obstacle } => {
                write!(f, "obstacle {obstacle} lies entirely outside the map")
            }
            Self::ObstaclesOverlap { first, second } => {
                write!(f, "obstacles {first} and {second} overlap or are identical")
            }
            Self::InvalidMinSeparation { value } => {
                write!(f, "minimum separation {value} must be finite and >= 0")
            }
            Self::SeparationViolated {
                obstacle,
                distance,
                required,
            } => write!(
                f,
                "goal is {distance} from obstacle {obstacle}, Assumption 1 needs >= {required}"
            ),
            Self::ObstacleCountMismatch { expected, found } => {
                write!(f, "scene needs {expected} obstacles, spec has {found}")
            }
        }
    }
}

impl core::error::Error for SceneError {}
