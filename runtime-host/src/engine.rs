//! Model loading and request evaluation: turns an [`ActionRequest`] into an [`ActionResponse`]
//! with policy-core's inference, validating every field first so no input can crash the server.
//!
//! # Terminal states
//! The paper's policy takes the null action in terminal states (goal or collision). The server
//! does not guess: the client asserts a terminal state with
//! [`FLAG_TERMINAL`](crate::wire::FLAG_TERMINAL) or asks for it to be classified with
//! [`FLAG_AUTO_TERMINAL`](crate::wire::FLAG_AUTO_TERMINAL), and the answer is policy-core's
//! `query::Policy::answer`, the same rule the C library follows.

use std::fmt;
use std::path::{Path, PathBuf};

use policy_core::actions::{ACTION_VECTORS, NULL_ACTION};
use policy_core::calibration::{quantize_as_exported, CalibrationError};
use policy_core::model::{ModelError, ModelView, Quantization};
use policy_core::query::{Policy, Reply};
/// Where the robot is, as the server classifies it for
/// [`FLAG_AUTO_TERMINAL`](crate::wire::FLAG_AUTO_TERMINAL): policy-core's.
pub use policy_core::scene::Region;

use crate::wire::{status, ActionRequest, ActionResponse, STATE_LEN};

/// Which weights to serve with: the file's own, or a weight format by its policy-core name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum QuantChoice {
    /// Whatever the model file holds.
    #[default]
    File,
    /// This format: the file's own, or (from an `f32` file) quantized at load time.
    Format(Quantization),
}

impl std::str::FromStr for QuantChoice {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s == "file" {
            return Ok(Self::File);
        }
        s.parse::<Quantization>().map(Self::Format).map_err(|_| {
            format!(
                "unknown weight format {s:?} (use file or one of {})",
                Quantization::NAMES.join(", ")
            )
        })
    }
}

impl fmt::Display for QuantChoice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::File => f.write_str("file"),
            Self::Format(q) => write!(f, "{q}"),
        }
    }
}

/// Why a model file cannot be served.
#[derive(Debug)]
#[non_exhaustive]
pub enum LoadError {
    /// The file could not be read.
    Io {
        /// The path that failed.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The bytes are not a valid model, or not of the paper's 8-150-150-9 shape.
    Model(ModelError),
    /// The requested kernel cannot run this file's weights.
    QuantMismatch {
        /// Scheme in the file.
        file: &'static str,
        /// Scheme requested.
        requested: QuantChoice,
    },
    /// Quantizing the float model at load time failed.
    Quantize(CalibrationError),
    /// The path is not a regular file (a FIFO, device or directory would block or mislead).
    NotRegularFile {
        /// The path.
        path: PathBuf,
    },
    /// The file is larger than any model ([`MAX_MODEL_FILE_BYTES`]).
    TooLarge {
        /// The path.
        path: PathBuf,
        /// Its size.
        bytes: u64,
    },
    /// A file's bytes were read but are not a model this server can run.
    InFile {
        /// The path.
        path: PathBuf,
        /// Why.
        error: Box<LoadError>,
    },
}

/// Largest model file the server reads; the paper's f32 network is about 100 KiB.
pub const MAX_MODEL_FILE_BYTES: u64 = 16 << 20;

impl fmt::Display for LoadError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Io { path, source } => write!(f, "cannot read {}: {source}", path.display()),
            Self::Model(e) => write!(f, "invalid model: {e}"),
            Self::QuantMismatch { file, requested } => write!(
                f,
                "model holds {file} weights; --quant {requested} needs {}",
                match requested {
                    QuantChoice::Format(Quantization::F32) => "an f32 file".to_owned(),
                    _ => format!("an f32 file (quantized at load time) or an {requested} file"),
                }
            ),
            Self::Quantize(e) => write!(f, "quantization at load time failed: {e}"),
            Self::NotRegularFile { path } => {
                write!(f, "{} is not a regular file", path.display())
            }
            Self::TooLarge { path, bytes } => write!(
                f,
                "{} has {bytes} bytes, more than any model ({MAX_MODEL_FILE_BYTES})",
                path.display()
            ),
            Self::InFile { path, error } => write!(f, "{}: {error}", path.display()),
        }
    }
}

impl std::error::Error for LoadError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Io { source, .. } => Some(source),
            Self::Model(e) => Some(e),
            Self::Quantize(e) => Some(e),
            Self::InFile { error, .. } => Some(error.as_ref()),
            _ => None,
        }
    }
}

/// Reads a model file and returns bytes ready for [`Engine::new`] (see [`prepare`]).
///
/// Only regular files of at most [`MAX_MODEL_FILE_BYTES`] are read, and the file is opened
/// without blocking: a FIFO put in the model's place must not stall the reload thread (and
/// with it reloads, dead-node cleanup and shutdown).
pub fn load_file(path: &Path, choice: QuantChoice) -> Result<Vec<u8>, LoadError> {
    use std::io::Read;
    use std::os::unix::fs::OpenOptionsExt;
    let io = |source| LoadError::Io {
        path: path.to_owned(),
        source,
    };
    let file = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(nix::fcntl::OFlag::O_NONBLOCK.bits())
        .open(path)
        .map_err(io)?;
    let meta = file.metadata().map_err(io)?;
    if !meta.is_file() {
        return Err(LoadError::NotRegularFile {
            path: path.to_owned(),
        });
    }
    let too_large = |bytes| LoadError::TooLarge {
        path: path.to_owned(),
        bytes,
    };
    if meta.len() > MAX_MODEL_FILE_BYTES {
        return Err(too_large(meta.len()));
    }
    let mut bytes = Vec::with_capacity(meta.len() as usize);
    file.take(MAX_MODEL_FILE_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(io)?;
    if bytes.len() as u64 > MAX_MODEL_FILE_BYTES {
        return Err(too_large(bytes.len() as u64));
    }
    prepare(bytes, choice).map_err(|error| LoadError::InFile {
        path: path.to_owned(),
        error: Box::new(error),
    })
}

/// Validates model bytes for `choice`, quantizing an `f32` model when an integer kernel is asked
/// for; the returned bytes always build an [`Engine`].
///
/// The quantized model is byte for byte the file `wdrq export --quant` writes with its default
/// calibration flags (policy-core's [`quantize_as_exported`]: 4,096 states from the authors'
/// scene generator, seed 7), whatever scene the header records; a model that should be
/// calibrated on other scenes is exported with `wdrq export --scenes` and served as it is.
pub fn prepare(bytes: Vec<u8>, choice: QuantChoice) -> Result<Vec<u8>, LoadError> {
    let view = ModelView::from_bytes(&bytes).map_err(LoadError::Model)?;
    let file = view.header().quant;
    let quant = match choice {
        QuantChoice::File => None,
        QuantChoice::Format(q) if q == file => None,
        // `q` differs from the file's format, so it is an integer one here.
        QuantChoice::Format(q) if file == Quantization::F32 => Some(q),
        QuantChoice::Format(_) => {
            return Err(LoadError::QuantMismatch {
                file: file.name(),
                requested: choice,
            })
        }
    };
    let Some(quant) = quant else {
        Engine::new(&bytes)?;
        return Ok(bytes);
    };
    let (owned, _report) = quantize_as_exported(&view, quant).map_err(LoadError::Quantize)?;
    let out = owned
        .encode()
        .map_err(|e| LoadError::Quantize(CalibrationError::Quantize(e)))?;
    Engine::new(&out)?;
    Ok(out)
}

/// A ready-to-serve model borrowing its weights from the model bytes.
pub struct Engine<'a> {
    policy: Policy<'a>,
}

impl fmt::Debug for Engine<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Engine")
            .field("model_id", &self.model_id())
            .field("quant", &self.quant_name())
            .finish()
    }
}

impl<'a> Engine<'a> {
    /// Validates the bytes and builds the kernel for the file's own quantization.
    pub fn new(bytes: &'a [u8]) -> Result<Self, LoadError> {
        let policy = Policy::from_bytes(bytes).map_err(LoadError::Model)?;
        Ok(Self { policy })
    }

    /// The model id (payload CRC-32).
    pub fn model_id(&self) -> u32 {
        self.policy.model_id()
    }

    /// The file's format name (`f32`, `i8`, `i8a16`, `i16`, `i8o16` or `i8a16o16`).
    pub fn quant_name(&self) -> &'static str {
        self.policy.view().header().quant.name()
    }

    /// The validated model view.
    pub fn view(&self) -> &ModelView<'a> {
        self.policy.view()
    }

    /// Inclusive bounds `(lo, hi)` every state coordinate must lie in.
    pub fn state_range(&self) -> ([f32; STATE_LEN], [f32; STATE_LEN]) {
        self.policy.state_range()
    }

    /// Answers one request with policy-core's [`Policy::answer`]; never panics, whatever the
    /// request holds.
    pub fn evaluate(&self, req: &ActionRequest) -> ActionResponse {
        let id = self.model_id();
        if req.reserved != 0 {
            return ActionResponse::rejected(req.sequence, status::BAD_FLAGS, id);
        }
        match self.policy.answer(&req.state, req.flags) {
            Ok(Reply { answer, flags, .. }) => {
                let action = answer.action.min(NULL_ACTION);
                ActionResponse {
                    sequence: req.sequence,
                    status: status::OK,
                    action: action as u32,
                    action_vector: ACTION_VECTORS[action],
                    q: answer.q,
                    model_id: id,
                    flags,
                    clamps: answer.clamps,
                }
            }
            Err(refusal) => ActionResponse::rejected(req.sequence, refusal.code(), id),
        }
    }

    /// Region of the robot position (policy-core's [`Policy::classify`]); `None` when the
    /// scene does not have exactly two obstacles.
    pub fn classify(&self, s: &[f32; STATE_LEN]) -> Option<Region> {
        self.policy.classify(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use policy_core::actions::policy_action;
    use policy_core::fixed::to_q16;

    use crate::wire::{FLAG_AUTO_TERMINAL, FLAG_TERMINAL, RESP_COLLISION, RESP_TERMINAL};

    const F32: &[u8] = include_bytes!("../../fixtures/placeholder-f32.wdrq");
    const WIDE: Quantization = Quantization::Int8WideOutput {
        activation_bits: 16,
    };
    const I8: &[u8] = include_bytes!("../../fixtures/placeholder-i8.wdrq");

    fn engine(bytes: &[u8]) -> Engine<'_> {
        match Engine::new(bytes) {
            Ok(e) => e,
            Err(e) => panic!("fixture rejected: {e}"),
        }
    }

    #[test]
    fn valid_request_matches_direct_inference() {
        let e = engine(F32);
        let state = [1.0, 2.0, 6.0, 5.0, -3.5, 0.0, 3.5, 0.0];
        let r = e.evaluate(&ActionRequest::new(7, state));
        let net = ModelView::from_bytes(F32).and_then(|v| v.f32_mlp::<8, 150, 150, 9>());
        let q = net.map(|n| n.q_values(&state)).unwrap_or([f32::NAN; 9]);
        assert_eq!((r.sequence, r.status, r.q), (7, status::OK, q));
        assert_eq!(r.action as usize, policy_action(&q, false));
        assert_eq!(r.action_vector, ACTION_VECTORS[r.action as usize]);
    }

    /// A finite model whose normalisation would overflow on a valid state (the largest
    /// weights a file may hold and a huge input scale, whose products reach +inf in the second
    /// layer) is refused at load, naming the field, instead of answering infinite Q-values.
    #[test]
    fn a_normalisation_that_overflows_is_refused_at_load() {
        let view = ModelView::from_bytes(F32).unwrap_or_else(|e| panic!("{e}"));
        let mut model = policy_core::model::OwnedModel::from_view(&view);
        for layer in model.layers.iter_mut() {
            let n = layer[0].len() / 4;
            layer[0] = policy_core::model::f32_bytes(&vec![policy_core::model::MAX_F32_WEIGHT; n]);
        }
        for s in model.header.norm_scale.iter_mut() {
            *s = 1e30;
        }
        let bytes =
            policy_core::model::encode_unvalidated(&model.body()).unwrap_or_else(|e| panic!("{e}"));
        let e = prepare(bytes, QuantChoice::File).expect_err("an overflowing model was loaded");
        assert!(
            matches!(
                e,
                LoadError::Model(ModelError::NormalisationOutOfRange {
                    field: "norm_scale",
                    input: 0,
                    ..
                })
            ),
            "{e}"
        );
        assert!(e.to_string().contains("norm_scale[0] = 1e30"), "{e}");
    }

    /// A FIFO or directory in the model's place is refused at once instead of blocking, and
    /// an invalid file's error names it.
    #[test]
    fn only_regular_files_are_read_and_errors_name_the_path() {
        let dir = std::env::temp_dir().join(format!("wdrq-host-load-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
        let fifo = dir.join("m.wdrq");
        nix::unistd::mkfifo(&fifo, nix::sys::stat::Mode::S_IRWXU).unwrap_or_else(|e| panic!("{e}"));
        // A blocking open would wait for a writer forever (the test would hang).
        let err = load_file(&fifo, QuantChoice::File).unwrap_err();
        assert!(matches!(err, LoadError::NotRegularFile { .. }), "{err}");
        assert!(err.to_string().contains("m.wdrq"), "{err}");
        let err = load_file(&dir, QuantChoice::File).unwrap_err();
        assert!(matches!(err, LoadError::NotRegularFile { .. }), "{err}");
        let junk = dir.join("junk.wdrq");
        std::fs::write(&junk, b"not a model").unwrap_or_else(|e| panic!("{e}"));
        let err = load_file(&junk, QuantChoice::File).unwrap_err();
        assert!(
            err.to_string()
                .starts_with(&format!("{}: invalid model", junk.display())),
            "{err}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// An int8 model with an int16 output layer is served through its own kernel.
    #[test]
    fn wide_output_model_matches_direct_inference() {
        const WIDE: &[u8] = include_bytes!("../../fixtures/placeholder-i8a16o16.wdrq");
        let e = engine(WIDE);
        assert_eq!(e.quant_name(), "i8a16o16");
        let state = [1.0, 2.0, 6.0, 5.0, -3.5, 0.0, 3.5, 0.0];
        let r = e.evaluate(&ActionRequest::new(9, state));
        let view = ModelView::from_bytes(WIDE).unwrap_or_else(|err| panic!("{err}"));
        let net = view
            .wide_output_mlp::<8, 150, 150, 9>()
            .unwrap_or_else(|err| panic!("{err}"));
        let out = net.q_values_portable(&state.map(to_q16));
        let scale = view.header().scales.output;
        assert_eq!(r.status, status::OK);
        assert_eq!(r.q, out.q.map(|v| v as f32 * scale));
        assert_eq!(r.action as usize, policy_action(&out.q, false));
    }

    #[test]
    fn bad_requests_get_status_codes() {
        let e = engine(I8);
        let ok = [0.0; 8];
        let mut req = ActionRequest::new(1, ok);
        req.flags = 1 << 7;
        assert_eq!(e.evaluate(&req).status, status::BAD_FLAGS);
        req.flags = 0;
        req.reserved = 1;
        assert_eq!(e.evaluate(&req).status, status::BAD_FLAGS);
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            let mut s = ok;
            s[3] = bad;
            let r = e.evaluate(&ActionRequest::new(2, s));
            assert_eq!((r.status, r.action), (status::NON_FINITE_STATE, 8));
        }
        let mut s = ok;
        s[6] = 1e9;
        assert_eq!(
            e.evaluate(&ActionRequest::new(3, s)).status,
            status::STATE_OUT_OF_RANGE
        );
        s[6] = -20.0; // the paper map [-10, 10] widened by 10 on each side: still accepted
        assert_eq!(e.evaluate(&ActionRequest::new(3, s)).status, status::OK);
    }

    #[test]
    fn terminal_flags_and_classification() {
        let e = engine(F32);
        let free = [0.0, 8.0, 6.0, 5.0, -3.5, 0.0, 3.5, 0.0];
        let mut req = ActionRequest::new(1, free);
        req.flags = FLAG_AUTO_TERMINAL;
        let r = e.evaluate(&req);
        assert_eq!((r.flags & RESP_TERMINAL, r.action < 8), (0, true));
        req.flags = FLAG_TERMINAL;
        assert_eq!(e.evaluate(&req).action, 8);
        // Robot inside a goal that the state moved to (-8, -8).
        let goal = [-8.0, -8.5, -8.0, -8.0, -3.5, 0.0, 3.5, 0.0];
        assert_eq!(e.classify(&goal), Some(Region::Goal));
        // Robot at (0, 7): free in the training scene, but obstacle 2 was moved onto it.
        let hit = [0.0, 7.0, 6.0, 5.0, -3.5, 0.0, 0.5, 6.0];
        assert_eq!(e.classify(&hit), Some(Region::Collision));
        let mut req = ActionRequest::new(2, hit);
        req.flags = FLAG_AUTO_TERMINAL;
        let r = e.evaluate(&req);
        assert_eq!((r.action, r.flags), (8, RESP_TERMINAL | RESP_COLLISION));
        assert_eq!(
            e.classify(&[10.5, 0.0, 6.0, 5.0, -3.5, 0.0, 3.5, 0.0]),
            Some(Region::Collision)
        );
    }

    #[test]
    fn quantization_choices() {
        let e = prepare(I8.to_vec(), QuantChoice::Format(Quantization::Int16)).unwrap_err();
        assert!(
            matches!(e, LoadError::QuantMismatch { file: "i8", .. }),
            "{e}"
        );
        assert!(
            e.to_string()
                .ends_with("--quant i16 needs an f32 file (quantized at load time) or an i16 file"),
            "{e}"
        );
        // No integer file turns back into floats: one kind of file serves --quant f32.
        let e = prepare(I8.to_vec(), QuantChoice::Format(Quantization::F32)).unwrap_err();
        assert!(
            e.to_string().ends_with("--quant f32 needs an f32 file"),
            "{e}"
        );
        assert!(prepare(
            I8.to_vec(),
            QuantChoice::Format(Quantization::Int8 { activation_bits: 8 })
        )
        .is_ok());
        let q = prepare(
            F32.to_vec(),
            QuantChoice::Format(Quantization::Int8 { activation_bits: 8 }),
        );
        let q = q.as_deref().map(Engine::new);
        assert!(matches!(
            q.as_ref().map(|e| e.as_ref().map(|e| e.quant_name())),
            Ok(Ok("i8"))
        ));
        let mut damaged = F32.to_vec();
        damaged[100] ^= 1;
        assert!(matches!(
            prepare(damaged, QuantChoice::File),
            Err(LoadError::Model(_))
        ));
        assert_eq!("i16".parse(), Ok(QuantChoice::Format(Quantization::Int16)));
        let wide = prepare(F32.to_vec(), QuantChoice::Format(WIDE));
        let wide = wide.as_deref().map(Engine::new);
        assert!(matches!(
            wide.as_ref().map(|e| e.as_ref().map(|e| e.quant_name())),
            Ok(Ok("i8a16o16"))
        ));
        assert_eq!("i8a16o16".parse(), Ok(QuantChoice::Format(WIDE)));
        assert_eq!(QuantChoice::Format(WIDE).to_string(), "i8a16o16");
        assert_eq!(
            "file".parse::<QuantChoice>().map(|c| c.to_string()),
            Ok("file".into())
        );
        assert!("i9"
            .parse::<QuantChoice>()
            .unwrap_err()
            .contains("i8a16o16"));
        assert!("i4"
            .parse::<QuantChoice>()
            .unwrap_err()
            .contains("unknown weight format \"i4\""));
    }
}
