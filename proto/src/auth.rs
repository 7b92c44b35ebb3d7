//! Bearer-token authentication as tonic interceptors: [`BearerToken`] adds
//! `authorization: Bearer <token>` to a client's calls, [`RequireBearer`] refuses a server call
//! without the right one with `UNAUTHENTICATED`.

use tonic::metadata::{Ascii, MetadataValue};
use tonic::service::Interceptor;
use tonic::{Request, Status};

/// Metadata key of the token.
pub const AUTHORIZATION: &str = "authorization";

/// Adds the token (when there is one) to every call of a client.
#[derive(Debug, Clone, Default)]
pub struct BearerToken(Option<MetadataValue<Ascii>>);

impl BearerToken {
    /// A client interceptor for `token`; `None` sends no header.
    pub fn new(token: Option<&str>) -> Result<Self, Status> {
        token
            .map(|t| format!("Bearer {t}").parse::<MetadataValue<Ascii>>().map_err(|_| Status::invalid_argument("the auth token must be printable ASCII")))
            .transpose()
            .map(Self)
    }
}

impl Interceptor for BearerToken {
    fn call(&mut self, mut request: Request<()>) -> Result<Request<()>, Status> {
        if let Some(v) = &self.0 {
            request.metadata_mut().insert(AUTHORIZATION, v.clone());
        }
        Ok(request)
    }
}

/// Lets a call through only with `authorization: Bearer <expected>` (every call when `expected`
/// is `None`).
#[derive(Debug, Clone, Default)]
pub struct RequireBearer {
    expected: Option<Vec<u8>>,
}

impl RequireBearer {
    /// A server interceptor for `token`.
    pub fn new(token: Option<&str>) -> Self {
        Self { expected: token.map(|t| format!("Bearer {t}").into_bytes()) }
    }
}

/// Compares without an early exit, so timing does not tell how much of a guess was right.
fn same(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

impl Interceptor for RequireBearer {
    fn call(&mut self, request: Request<()>) -> Result<Request<()>, Status> {
        let Some(expected) = &self.expected else { return Ok(request) };
        match request.metadata().get(AUTHORIZATION) {
            None => Err(Status::unauthenticated("missing `authorization: Bearer <token>` metadata")),
            Some(v) if same(v.as_bytes(), expected) => Ok(request),
            Some(_) => Err(Status::unauthenticated("wrong auth token")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_server_check_accepts_only_the_client_token() {
        let mut client = BearerToken::new(Some("s3cret")).expect("ascii");
        let mut server = RequireBearer::new(Some("s3cret"));
        assert!(server.call(client.call(Request::new(())).expect("client")).is_ok());
        let missing = server.call(Request::new(())).expect_err("no header");
        assert_eq!(missing.code(), tonic::Code::Unauthenticated);
        let mut other = BearerToken::new(Some("guess")).expect("ascii");
        let wrong = server.call(other.call(Request::new(())).expect("client")).expect_err("wrong");
        assert_eq!(wrong.code(), tonic::Code::Unauthenticated);
        assert!(RequireBearer::new(None).call(Request::new(())).is_ok());
    }
}
