//! Boot-time model loading: zero-copy, validated views of blobs that `include_bytes!` put in
//! flash. Nothing is copied to RAM: the networks borrow the weight bytes in place.
//!
//! `build.rs` runs policy-core's full `ModelView::from_bytes` on every embedded file; at boot
//! the image re-checks envelope, CRC and structure with `from_trusted_bytes`, which links no
//! float code (the integer images run on an FPU-less Cortex-M3).

use policy_core::fixed::{FixedMlp, FixedScheme};
use policy_core::model::{ModelError, ModelView};
use policy_core::network::{HIDDEN, INPUTS, OUTPUTS};

/// The float network.
pub type F32Net = policy_core::network::F32Net<'static>;
/// The int8 network.
pub type Int8Net = policy_core::network::Int8Net<'static>;
/// The int16 network.
pub type Int16Net = policy_core::network::Int16Net<'static>;
/// The int8 network with an int16 output layer.
pub type Int8WideNet = policy_core::network::Int8WideNet<'static>;

/// A validated network with its model id (payload CRC-32) and quantization name.
pub struct Loaded<N> {
    /// The network.
    pub net: N,
    /// Payload CRC-32.
    pub id: u32,
    /// The format's name (`f32`, `i8`, `i8a16`, `i16`, `i8o16` or `i8a16o16`).
    pub quant: &'static str,
}

/// Validates a float model.
pub fn f32_model(bytes: &'static [u8]) -> Result<Loaded<F32Net>, ModelError> {
    let view = ModelView::from_trusted_bytes(bytes)?;
    Ok(Loaded {
        net: view.f32_mlp()?,
        id: view.model_id(),
        quant: view.header().quant.name(),
    })
}

/// Validates an integer model.
pub fn int_model<S: FixedScheme>(
    bytes: &'static [u8],
) -> Result<Loaded<FixedMlp<'static, S, INPUTS, HIDDEN, HIDDEN, OUTPUTS>>, ModelError> {
    let view = ModelView::from_trusted_bytes(bytes)?;
    Ok(Loaded {
        net: view.fixed_mlp()?,
        id: view.model_id(),
        quant: view.header().quant.name(),
    })
}

/// Validates an int8 model with an int16 output layer (`i8o16` or `i8a16o16`).
pub fn wide_model(bytes: &'static [u8]) -> Result<Loaded<Int8WideNet>, ModelError> {
    let view = ModelView::from_trusted_bytes(bytes)?;
    Ok(Loaded {
        net: view.wide_output_mlp()?,
        id: view.model_id(),
        quant: view.header().quant.name(),
    })
}

/// Prints why the embedded model was refused and exits with [`status::MODEL_REJECTED`].
pub fn reject(e: ModelError) -> ! {
    cortex_m_semihosting::hprintln!("model rejected: {}", e);
    crate::board::exit(crate::status::MODEL_REJECTED)
}

/// Validates an int8 model and wraps it for the DSP kernel (same bytes, same checks).
#[cfg(wdrq_dsp)]
pub fn dsp_int8_model(
    bytes: &'static [u8],
) -> Result<Loaded<policy_core::arm::dsp::PaperDsp<'static>>, ModelError> {
    let view = ModelView::from_trusted_bytes(bytes)?;
    // The shape and scheme checks with policy-core's own errors.
    let _: Int8Net = view.fixed_mlp()?;
    dsp_loaded(&view)
}

/// Validates an int8 model with an int16 output layer and wraps it for the DSP kernels.
#[cfg(wdrq_dsp)]
pub fn dsp_wide_model(
    bytes: &'static [u8],
) -> Result<Loaded<policy_core::arm::dsp::PaperDspWide<'static>>, ModelError> {
    let view = ModelView::from_trusted_bytes(bytes)?;
    let _: Int8WideNet = view.wide_output_mlp()?;
    dsp_loaded(&view)
}

/// The DSP network over a checked view's blobs.
#[cfg(wdrq_dsp)]
fn dsp_loaded<SO: FixedScheme>(
    view: &ModelView<'static>,
) -> Result<Loaded<policy_core::arm::dsp::DspInt8<'static, SO>>, ModelError> {
    Ok(Loaded {
        net: policy_core::arm::dsp::DspInt8::from_view(view)?,
        id: view.model_id(),
        quant: view.header().quant.name(),
    })
}

/// Validates a float model and wraps it for the register-blocked f32 kernel (same bytes).
#[cfg(wdrq_fpu)]
pub fn fast_f32_model(
    bytes: &'static [u8],
) -> Result<Loaded<policy_core::arm::fpu::FastF32<'static>>, ModelError> {
    let view = ModelView::from_trusted_bytes(bytes)?;
    let portable = view.f32_mlp()?;
    Ok(Loaded {
        net: policy_core::arm::fpu::FastF32::from_view(&view, portable),
        id: view.model_id(),
        quant: view.header().quant.name(),
    })
}
