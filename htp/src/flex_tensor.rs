//! Moving between burn-flex tensors and plain `f32` slices, for this crate's fused operations
//! ([`crate::attention`], [`crate::linear`]), and telling whether a tensor lives on flex.

use burn::backend::DispatchDevice;
use burn::backend::flex::FlexTensor;
use burn::tensor::{DType, Tensor, TensorData};

/// Whether `t` lives on burn-flex (with or without autodiff): only there do the fused
/// kernels run; other backends take burn's own ops.
pub fn is_flex<const D: usize>(t: &Tensor<D>) -> bool {
    matches!(t.device().as_dispatch().clone().inner(), DispatchDevice::Flex(_))
}

/// `t` as a contiguous f32 tensor (a cheap handle clone when it already is one).
pub fn values(t: &FlexTensor) -> FlexTensor {
    let t = t.to_contiguous();
    assert_eq!(t.dtype(), DType::F32, "fused ops run in f32");
    t
}

/// The values of a tensor [`values`] returned.
pub fn slice(t: &FlexTensor) -> &[f32] {
    t.as_slice::<f32>().unwrap_or_else(|| unreachable!("values() made it contiguous f32"))
}

/// A flex tensor owning `data` with `shape` (no copy: the vector becomes its storage).
pub fn flex(data: Vec<f32>, shape: Vec<usize>) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(data, shape))
}
