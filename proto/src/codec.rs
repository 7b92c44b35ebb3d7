//! The gRPC codec of every `mantm.v1` method: prost's, except that a `TrajectoryChunk` is
//! checked by [`crate::wire_limits::check_chunk`] before it is decoded, so a hostile chunk is
//! refused with `INVALID_ARGUMENT` (reason `INVALID_CHUNK`) before it can allocate.

use crate::refusal::Refusal;
use crate::v1;
use crate::wire_limits::check_chunk;
use prost::bytes::Buf;
use std::any::TypeId;
use std::marker::PhantomData;
use tonic::Status;
use tonic::codec::{BufferSettings, Codec, DecodeBuf, Decoder};
use tonic_prost::{ProstCodec, ProstDecoder, ProstEncoder};

/// [`ProstCodec`] with the wire check of trajectory chunks (named in `build.rs`).
#[derive(Debug, Clone)]
pub struct CheckedCodec<T, U> {
    _types: PhantomData<(T, U)>,
}

impl<T, U> Default for CheckedCodec<T, U> {
    fn default() -> Self {
        Self { _types: PhantomData }
    }
}

impl<T, U> Codec for CheckedCodec<T, U>
where
    T: prost::Message + Send + 'static,
    U: prost::Message + Default + Send + 'static,
{
    type Encode = T;
    type Decode = U;
    type Encoder = ProstEncoder<T>;
    type Decoder = CheckedDecoder<U>;

    fn encoder(&mut self) -> Self::Encoder {
        ProstCodec::<T, U>::raw_encoder(BufferSettings::default())
    }

    fn decoder(&mut self) -> Self::Decoder {
        CheckedDecoder { inner: ProstDecoder::new(BufferSettings::default()) }
    }
}

/// [`check_chunk`], refusing as the learner refuses an invalid chunk (and counting it).
fn check(bytes: &[u8]) -> Result<(), Status> {
    check_chunk(bytes).map(drop).map_err(|e| {
        metrics::counter!("mantm_chunks_rejected_total", "reason" => format!("invalid_{}", e.field())).increment(1);
        Refusal::Invalid.status(format!("TrajectoryChunk: {e}"))
    })
}

/// Decodes `U`, checking the wire bytes first when `U` is a trajectory chunk.
#[derive(Debug)]
pub struct CheckedDecoder<U> {
    inner: ProstDecoder<U>,
}

impl<U: prost::Message + Default + 'static> Decoder for CheckedDecoder<U> {
    type Item = U;
    type Error = Status;

    fn decode(&mut self, buf: &mut DecodeBuf<'_>) -> Result<Option<U>, Status> {
        // The one message type a client sends that can be large: the generated code names
        // codecs per method, so the check is chosen by type here.
        if TypeId::of::<U>() == TypeId::of::<v1::TrajectoryChunk>() {
            if buf.chunk().len() == buf.remaining() {
                check(buf.chunk())?;
            } else {
                // Not contiguous (never with tonic's buffers today): check and decode a copy.
                let bytes = buf.copy_to_bytes(buf.remaining());
                check(&bytes)?;
                return U::decode(bytes).map(Some).map_err(|e| Status::internal(e.to_string()));
            }
        }
        self.inner.decode(buf)
    }

    fn buffer_settings(&self) -> BufferSettings {
        self.inner.buffer_settings()
    }
}
