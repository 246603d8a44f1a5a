//! `wdrq.Model`: a validated model file and policy-core's network over it.

use std::collections::HashMap;
use std::path::PathBuf;

use policy_core::header::{ModelHeader, Quantization};
use policy_core::network::{Network, INPUTS, OUTPUTS};
use policy_core::query::{Policy, AUTO_TERMINAL};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};
use rayon::prelude::*;
use trainer::calibration::quantize_model;
use trainer::cli::Command;
use trainer::import::import_bytes;
use trainer::model_export::export_model;
use trainer::settings::scene_generator;

use crate::arrays::{column_out, rows_out, states_of};
use crate::cli::{cli_args, json_to_py, parse_cli};
use crate::errors::{to_py, wdrq_error};

/// States a parallel work item takes: large enough to amortise rayon, small enough to balance.
const CHUNK: usize = 256;

self_cell::self_cell!(
    /// A model file's bytes and policy-core's policy over them, validated once: the checksum
    /// and content checks cost about half a millisecond, more than a batch of 100 states.
    struct Loaded {
        owner: Vec<u8>,
        #[covariant]
        dependent: Policy,
    }
);

/// A Q-network in a `.wdrq` file: f32, i16 or the int8 family, run by policy-core.
///
/// Q-values and actions are computed exactly as `wdrq eval`, the iceoryx2 server and the
/// firmware compute them: integer networks take the argmax over their own integers.
#[pyclass(module = "wdrq", frozen)]
pub struct Model {
    loaded: Loaded,
    path: Option<PathBuf>,
    /// The quantizer's report when this model came from [`Model::quantize`].
    quantization: Option<serde_json::Value>,
}

impl Model {
    /// A model over validated `bytes`.
    pub fn new(bytes: Vec<u8>, path: Option<PathBuf>) -> PyResult<Self> {
        let named = |e: &dyn std::fmt::Display| match &path {
            Some(p) => wdrq_error(format!("{}: {e}", p.display())),
            None => wdrq_error(format!("model bytes: {e}")),
        };
        let loaded = Loaded::try_new(bytes, |b| Policy::from_bytes(b)).map_err(|e| named(&e))?;
        Ok(Self {
            loaded,
            path,
            quantization: None,
        })
    }

    /// The file's bytes.
    pub fn bytes(&self) -> &[u8] {
        self.loaded.borrow_owner()
    }

    /// The validated policy (network, view, scene).
    pub fn policy(&self) -> &Policy<'_> {
        self.loaded.borrow_dependent()
    }

    /// The network.
    pub fn network(&self) -> Network<'_> {
        *self.policy().network()
    }

    /// The file's header.
    pub fn header(&self) -> &ModelHeader {
        self.policy().view().header()
    }

    /// The name errors and reports give the model.
    pub fn name(&self) -> String {
        match &self.path {
            Some(p) => p.display().to_string(),
            None => "<bytes>".into(),
        }
    }
}

#[pymethods]
impl Model {
    /// Loads and validates a `.wdrq` file.
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Self> {
        let bytes = trainer::files::read_regular(&path)
            .map_err(|e| wdrq_error(format!("{}: {e}", path.display())))?;
        Self::new(bytes, Some(path))
    }

    /// Validates the bytes of a `.wdrq` file.
    #[staticmethod]
    fn from_bytes(data: &[u8]) -> PyResult<Self> {
        Self::new(data.to_vec(), None)
    }

    /// Imports a safetensors file with `wdrq import`'s options as keywords (`preset="authors"`,
    /// `output_order="2,3,4,5,6,7,0,1,8"`, `dueling=["value", "adv"]`, `input="raw"`, ...).
    #[staticmethod]
    #[pyo3(signature = (path, **options))]
    fn import_safetensors(path: PathBuf, options: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let bytes = trainer::files::read_regular(&path)
            .map_err(|e| wdrq_error(format!("{}: {e}", path.display())))?;
        Self::import_with(&bytes, path, options)
    }

    /// A model from numpy weights, a dict of tensor name to array in PyTorch's `[out, in]`
    /// layout (`fc1.weight`, `fc1.bias`, ...), read under `wdrq import`'s options as keywords.
    #[staticmethod]
    #[pyo3(signature = (tensors, **options))]
    fn from_arrays(
        tensors: &Bound<'_, PyDict>,
        options: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let mut owned: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
        let np = tensors.py().import("numpy")?;
        for (name, array) in tensors.iter() {
            let name: String = name.extract()?;
            let array = np.call_method1("ascontiguousarray", (array, np.getattr("float32")?))?;
            let array: numpy::PyReadonlyArrayDyn<'_, f32> = array.extract()?;
            use numpy::PyUntypedArrayMethods as _;
            let shape = array.shape().to_vec();
            let data = array
                .as_slice()
                .map_err(|e| wdrq_error(format!("{name}: {e}")))?
                .iter()
                .flat_map(|v| v.to_le_bytes())
                .collect();
            owned.push((name, shape, data));
        }
        let views = owned
            .iter()
            .map(|(name, shape, data)| {
                safetensors::tensor::TensorView::new(safetensors::Dtype::F32, shape.clone(), data)
                    .map(|v| (name.clone(), v))
                    .map_err(|e| wdrq_error(format!("{name}: {e}")))
            })
            .collect::<PyResult<HashMap<_, _>>>()?;
        let bytes = safetensors::serialize(views, None).map_err(to_py)?;
        Self::import_with(&bytes, PathBuf::from("arrays"), options)
    }

    /// The file's bytes.
    fn to_bytes<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        PyBytes::new(py, self.bytes())
    }

    /// Writes the `.wdrq` file as it is.
    fn save(&self, path: PathBuf) -> PyResult<()> {
        trainer::files::write_atomic(&path, self.bytes()).map_err(wdrq_error)
    }

    /// Weight format: one of `wdrq.FORMATS` (`f32`, `i16`, `i8`, `i8a16`, `i8o16`, `i8a16o16`).
    #[getter]
    fn format(&self) -> PyResult<&'static str> {
        Ok(self.header().quant.name())
    }

    /// The file's header as a dict (architecture, scales, normalisation, scene, reward,
    /// dynamics, training metadata), as `wdrq inspect --json` prints it.
    #[getter]
    fn header_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        json_to_py(py, &serde_json::to_value(self.header()).map_err(to_py)?)
    }

    /// The scene the model was trained for (bounds, goal, obstacles), as a dict.
    #[getter]
    fn scene<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        json_to_py(
            py,
            &serde_json::to_value(&self.header().scene).map_err(to_py)?,
        )
    }

    /// The file's model id (its CRC), as the server and the firmware report it.
    #[getter]
    fn model_id(&self) -> u32 {
        self.policy().model_id()
    }

    /// Where the model was loaded from, if from a file.
    #[getter]
    fn path(&self) -> Option<PathBuf> {
        self.path.clone()
    }

    /// The quantizer's report (clamps, calibration) of a model made by `quantize`, else None.
    #[getter]
    fn quantization<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        self.quantization
            .as_ref()
            .map(|v| json_to_py(py, v))
            .transpose()
    }

    /// Q-values of `(N, 8)` raw states (metres) as an `(N, 9)` float32 array, in the model's
    /// units (integer outputs times the output scale for integer networks).
    fn q_values<'py>(&self, states: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        let py = states.py();
        let input = states_of(states)?;
        let net = self.network();
        let q = py.detach(|| {
            let mut q = vec![0.0_f32; input.rows.len() * OUTPUTS];
            q.par_chunks_mut(CHUNK * OUTPUTS)
                .zip(input.rows.par_chunks(CHUNK))
                .for_each(|(out, rows)| {
                    for (o, s) in out.chunks_exact_mut(OUTPUTS).zip(rows) {
                        o.copy_from_slice(&net.q_values(s));
                    }
                });
            q
        });
        rows_out(py, q, OUTPUTS, input.single)
    }

    /// An integer network's own output integers for `(N, 8)` states, `(N, 9)` int32
    /// (Q-value = integer x the output scale); a float model raises.
    fn q_integers<'py>(&self, states: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        let py = states.py();
        let input = states_of(states)?;
        let net = self.network();
        if self.header().quant == Quantization::F32 {
            return Err(wdrq_error(format!(
                "{}: a float model has no output integers",
                self.name()
            )));
        }
        let q = py.detach(|| {
            let mut q = vec![0_i32; input.rows.len() * OUTPUTS];
            q.par_chunks_mut(CHUNK * OUTPUTS)
                .zip(input.rows.par_chunks(CHUNK))
                .for_each(|(out, rows)| {
                    for (o, s) in out.chunks_exact_mut(OUTPUTS).zip(rows) {
                        if let (_, Some(ints)) = net.answer_with_integers(s, false) {
                            o.copy_from_slice(&ints);
                        }
                    }
                });
            q
        });
        rows_out(py, q, OUTPUTS, input.single)
    }

    /// Greedy actions of `(N, 8)` states, `(N,)` int64: the best of the eight moves (action k
    /// moves at k x 45 degrees from +x). With `auto_terminal=True` a state whose robot is in
    /// the goal or a collision (against the model's scene moved to the state's centres) gets
    /// the null action 8, as the server's AUTO_TERMINAL flag does; a state the server would
    /// refuse (non-finite, far off the map) raises, naming its row.
    #[pyo3(signature = (states, auto_terminal = false))]
    fn act<'py>(
        &self,
        states: &Bound<'py, PyAny>,
        auto_terminal: bool,
    ) -> PyResult<Bound<'py, PyAny>> {
        let py = states.py();
        let input = states_of(states)?;
        let actions: Vec<i64> = if auto_terminal {
            let policy = self.policy();
            let answered: Result<Vec<i64>, String> = py.detach(|| {
                input
                    .rows
                    .par_iter()
                    .enumerate()
                    .map(|(row, s)| {
                        policy
                            .answer(s, AUTO_TERMINAL)
                            .map(|r| r.answer.action as i64)
                            .map_err(|e| format!("states row {row}: refused ({e})"))
                    })
                    .collect()
            });
            answered.map_err(wdrq_error)?
        } else {
            let net = self.network();
            py.detach(|| {
                input
                    .rows
                    .par_iter()
                    .map(|s| net.action(s) as i64)
                    .collect()
            })
        };
        column_out(py, actions, input.single)
    }

    /// This float model quantized to `quant` on calibration states, as `wdrq export --quant`
    /// does (same options and defaults); the report is in the new model's `quantization`.
    #[pyo3(signature = (quant, *, calibration_states = 4096, channel_scales = "wide", scenes = "authors", seed = 7))]
    fn quantize(
        &self,
        py: Python<'_>,
        quant: &str,
        calibration_states: usize,
        channel_scales: &str,
        scenes: &str,
        seed: u64,
    ) -> PyResult<Self> {
        use clap::ValueEnum as _;
        let quant: Quantization = quant
            .parse()
            .map_err(|e| wdrq_error(format!("quant {quant:?}: {e}")))?;
        let scales = trainer::cli::ChannelScalesArg::from_str(channel_scales, true)
            .map_err(|e| wdrq_error(format!("channel_scales: {e}")))?;
        let (generator, _) = scene_generator(scenes).map_err(wdrq_error)?;
        let view = self.policy().view();
        if view.header().quant != Quantization::F32 {
            return Err(wdrq_error(format!(
                "{}: holds {} weights; only a float model is quantized",
                self.name(),
                view.header().quant.name()
            )));
        }
        let (model, report) = py
            .detach(|| {
                quantize_model(
                    view,
                    quant,
                    scales.into(),
                    &generator,
                    calibration_states,
                    seed,
                )
                .map_err(|e| e.to_string())
                .and_then(|(m, r, _)| Ok((m.encode().map_err(|e| e.to_string())?, r)))
            })
            .map_err(wdrq_error)?;
        let mut out = Self::new(model, None)?;
        out.quantization = Some(serde_json::json!({
            "quant": quant.name(),
            "calibration_states": report.calibration_states,
            "weight_clamps": report.weight_clamps,
            "bias_clamps": report.bias_clamps,
        }));
        Ok(out)
    }

    /// Writes the model with `wdrq export`'s options as keywords (`quant="i8a16o16"`,
    /// `format="safetensors"` or `"c"`, `c_symbol`, `calibration_states`, `fine_tune_rounds`,
    /// ...) and returns its report (the `--json` output). Without `quant` a `.wdrq` export
    /// writes the file as it is.
    #[pyo3(signature = (path, **options))]
    fn export<'py>(
        &self,
        py: Python<'py>,
        path: PathBuf,
        options: Option<&Bound<'py, PyDict>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let mut words = vec![
            "export".to_string(),
            "--model".to_string(),
            self.name(),
            "--out".to_string(),
            path.display().to_string(),
        ];
        let flags = cli_args(options)?;
        let plain = !flags.iter().any(|f| f == "--quant" || f == "--format");
        if plain {
            self.save(path.clone())?;
            let report = serde_json::json!({
                "out": path.display().to_string(),
                "quant": self.header().quant.name(),
                "bytes": self.bytes().len(),
            });
            return json_to_py(py, &report);
        }
        words.extend(flags);
        let Command::Export(args) = parse_cli(words)? else {
            return Err(wdrq_error("export: the CLI parsed another command"));
        };
        let written = py
            .detach(|| export_model(self.bytes(), &args))
            .map_err(wdrq_error)?;
        json_to_py(py, &written.report)
    }

    fn __repr__(&self) -> String {
        format!(
            "wdrq.Model({}, format={}, id={:08x}, {} bytes)",
            self.name(),
            self.header().quant.name(),
            self.policy().model_id(),
            self.bytes().len()
        )
    }

    fn __len__(&self) -> usize {
        self.bytes().len()
    }

    /// The number of inputs and outputs: `(8, 9)`.
    #[getter]
    fn shape(&self) -> (usize, usize) {
        (INPUTS, OUTPUTS)
    }
}

impl Model {
    /// `wdrq import` of safetensors `bytes` (named `name`) with `options` as its flags.
    fn import_with(
        bytes: &[u8],
        name: PathBuf,
        options: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let mut words = vec![
            "import".to_string(),
            name.display().to_string(),
            "--out".to_string(),
            "unused.wdrq".to_string(),
        ];
        words.extend(cli_args(options)?);
        let Command::Import(args) = parse_cli(words)? else {
            return Err(wdrq_error("import: the CLI parsed another command"));
        };
        let imported = import_bytes(bytes, &args).map_err(wdrq_error)?;
        Self::new(imported.model, None)
    }
}
