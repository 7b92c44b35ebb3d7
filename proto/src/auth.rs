//! Bearer-token authentication as tonic interceptors: [`BearerToken`] adds
//! `authorization: Bearer <token>` to a client's calls, [`RequireBearer`] refuses a server call
//! without a right one with `UNAUTHENTICATED` and tags the others with their [`Role`].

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

/// Who a credential speaks for: an actor may use every service; an evaluation client only the
/// `Evaluation` service and reflection (every `Learner` RPC answers it `PERMISSION_DENIED`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// Registers, pushes trajectories, watches weights (and may evaluate).
    Actor,
    /// Evaluates and lists maps and planners.
    Evaluator,
}

impl Role {
    /// The role [`RequireBearer`] gave a server call (none when no interceptor ran: refuse).
    pub fn of<T>(request: &Request<T>) -> Option<Self> {
        request.extensions().get::<Self>().copied()
    }
}

/// Tokens shorter than this are refused at start-up.
pub const MIN_TOKEN_BYTES: usize = 16;

/// Tokens from examples and templates, refused at start-up whatever their length.
pub const PLACEHOLDER_TOKENS: [&str; 6] = ["replace-me-before-deploying", "changeme", "change-me", "secret", "password", "token"];

/// Why a server token is refused at start-up.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TokenError {
    /// Shorter than [`MIN_TOKEN_BYTES`].
    #[error("the {0} token is shorter than {MIN_TOKEN_BYTES} bytes (make one with `openssl rand -hex 32`)")]
    Short(&'static str),
    /// One of [`PLACEHOLDER_TOKENS`].
    #[error("the {0} token is a placeholder from the examples: set a secret of your own (`openssl rand -hex 32`)")]
    Placeholder(&'static str),
    /// Not printable ASCII, so it cannot travel in a header.
    #[error("the {0} token must be printable ASCII")]
    NotAscii(&'static str),
    /// The actor and evaluation tokens are the same.
    #[error("the actor and evaluation tokens must differ")]
    Same,
    /// An evaluation token without an actor token would leave the `Learner` service open.
    #[error("an evaluation token needs an actor token too")]
    EvalOnly,
}

/// Checks one token a server is to require: refuses a token that is too short or a known placeholder; `which` names it in the error.
pub fn check_token(token: &str, which: &'static str) -> Result<(), TokenError> {
    if !token.bytes().all(|b| b.is_ascii_graphic()) {
        return Err(TokenError::NotAscii(which));
    }
    if PLACEHOLDER_TOKENS.iter().any(|p| p.eq_ignore_ascii_case(token)) {
        return Err(TokenError::Placeholder(which));
    }
    if token.len() < MIN_TOKEN_BYTES {
        return Err(TokenError::Short(which));
    }
    Ok(())
}

/// Lets a call through only with `authorization: Bearer <token>` for one of the tokens, and
/// tags it with that token's [`Role`]; with no tokens every call passes as an actor.
#[derive(Debug, Clone, Default)]
pub struct RequireBearer {
    actor: Option<Vec<u8>>,
    evaluator: Option<Vec<u8>>,
}

impl RequireBearer {
    /// A server interceptor for the actor token and the evaluation token, each checked.
    pub fn new(actor: Option<&str>, evaluator: Option<&str>) -> Result<Self, TokenError> {
        match (actor, evaluator) {
            (None, Some(_)) => return Err(TokenError::EvalOnly),
            (Some(a), Some(e)) if a == e => return Err(TokenError::Same),
            _ => {}
        }
        if let Some(a) = actor {
            check_token(a, "actor")?;
        }
        if let Some(e) = evaluator {
            check_token(e, "evaluation")?;
        }
        let header = |t: &str| format!("Bearer {t}").into_bytes();
        Ok(Self { actor: actor.map(header), evaluator: evaluator.map(header) })
    }

    /// Whether calls need a token.
    pub fn is_required(&self) -> bool {
        self.actor.is_some()
    }

    /// Whether an evaluation token is accepted.
    pub fn has_evaluator(&self) -> bool {
        self.evaluator.is_some()
    }
}

/// Lower-case hex of `bytes` (tokens are made and carried in it).
pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Compares without an early exit, so timing does not tell how much of a guess was right.
pub fn same(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

impl Interceptor for RequireBearer {
    fn call(&mut self, mut request: Request<()>) -> Result<Request<()>, Status> {
        let role = match (&self.actor, request.metadata().get(AUTHORIZATION)) {
            (None, _) => Role::Actor,
            (Some(_), None) => return Err(Status::unauthenticated("missing `authorization: Bearer <token>` metadata")),
            (Some(actor), Some(v)) => {
                let v = v.as_bytes();
                // Both compared, so timing does not tell which one a guess was near.
                let (is_actor, is_evaluator) = (same(v, actor), self.evaluator.as_deref().is_some_and(|e| same(v, e)));
                match (is_actor, is_evaluator) {
                    (true, _) => Role::Actor,
                    (false, true) => Role::Evaluator,
                    (false, false) => return Err(Status::unauthenticated("wrong auth token")),
                }
            }
        };
        request.extensions_mut().insert(role);
        Ok(request)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ACTOR: &str = "actor-token-0123456789";
    const EVAL: &str = "eval-token-0123456789";

    fn role(server: &mut RequireBearer, token: Option<&str>) -> Result<Role, tonic::Code> {
        let request = BearerToken::new(token).expect("ascii").call(Request::new(())).expect("client");
        server.call(request).map(|r| Role::of(&r).expect("tagged")).map_err(|s| s.code())
    }

    #[test]
    fn each_token_gets_its_role_and_others_are_unauthenticated() {
        let mut server = RequireBearer::new(Some(ACTOR), Some(EVAL)).expect("valid");
        assert_eq!(role(&mut server, Some(ACTOR)), Ok(Role::Actor));
        assert_eq!(role(&mut server, Some(EVAL)), Ok(Role::Evaluator));
        assert_eq!(role(&mut server, None), Err(tonic::Code::Unauthenticated));
        assert_eq!(role(&mut server, Some("guess-guess-guess-guess")), Err(tonic::Code::Unauthenticated));
        let mut open = RequireBearer::new(None, None).expect("open");
        assert!(!open.is_required());
        assert_eq!(role(&mut open, None), Ok(Role::Actor));
    }

    #[test]
    fn weak_tokens_are_refused() {
        assert_eq!(RequireBearer::new(Some("short"), None).expect_err("short"), TokenError::Short("actor"));
        assert_eq!(RequireBearer::new(Some("replace-me-before-deploying"), None).expect_err("placeholder"), TokenError::Placeholder("actor"));
        assert_eq!(RequireBearer::new(Some(ACTOR), Some("tiny")).expect_err("short"), TokenError::Short("evaluation"));
        assert_eq!(RequireBearer::new(Some(ACTOR), Some(ACTOR)).expect_err("same"), TokenError::Same);
        assert_eq!(RequireBearer::new(None, Some(EVAL)).expect_err("eval only"), TokenError::EvalOnly);
        assert_eq!(RequireBearer::new(Some("with space 0123456789"), None).expect_err("space"), TokenError::NotAscii("actor"));
    }
}
