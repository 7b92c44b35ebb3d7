//! Why the learner refused a pushed chunk: a closed set that travels in the status details as a
//! `google.rpc.ErrorInfo` (domain [`Refusal::DOMAIN`], reason [`Refusal::reason`]), so an actor
//! acts on the reason and never on a message's wording.

use tonic::{Code, Status};
use tonic_types::{ErrorDetails, StatusExt};

/// A refusal of `PushChunk`, and what the actor should do about it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// The learner is shutting down (`UNAVAILABLE`): reconnect, then resend.
    Stopping,
    /// The chunk is malformed (`INVALID_ARGUMENT`): drop it.
    Invalid,
    /// Its policy is another learner run's (`FAILED_PRECONDITION`): drop it.
    OtherIncarnation,
    /// Its policy is newer than the learner's (`FAILED_PRECONDITION`): drop it.
    FutureVersion,
    /// Its policy is too many versions old (`FAILED_PRECONDITION`): drop it.
    StaleVersion,
    /// The actor's session is not registered (`FAILED_PRECONDITION`): register again, resend.
    UnknownSession,
    /// Another push of the same sequence is under way (`RESOURCE_EXHAUSTED`): wait, resend.
    InFlight,
    /// The sequence is far outside the actor's window (`INVALID_ARGUMENT`): drop it.
    SequenceWindow,
    /// The ingest queue stayed full (`RESOURCE_EXHAUSTED`): wait, resend.
    QueueFull,
    /// As many chunks as the learner receives at once are being received (`RESOURCE_EXHAUSTED`):
    /// wait, resend.
    Busy,
}

/// What an actor does with a chunk the learner did not take.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Remedy {
    /// Refused for good: drop the chunk.
    Drop,
    /// Wait and send the same chunk again on this connection.
    Retry,
    /// The connection or the session is gone: reconnect, then resend.
    Reconnect,
}

impl Refusal {
    /// The `ErrorInfo` domain of mantm's refusals.
    pub const DOMAIN: &'static str = "mantm.v1";
    /// Every refusal.
    pub const ALL: [Self; 10] = [
        Self::Stopping,
        Self::Invalid,
        Self::OtherIncarnation,
        Self::FutureVersion,
        Self::StaleVersion,
        Self::UnknownSession,
        Self::InFlight,
        Self::SequenceWindow,
        Self::QueueFull,
        Self::Busy,
    ];

    /// The `ErrorInfo` reason (UPPER_SNAKE_CASE, as Google's API guidelines write them).
    pub fn reason(self) -> &'static str {
        match self {
            Self::Stopping => "STOPPING",
            Self::Invalid => "INVALID_CHUNK",
            Self::OtherIncarnation => "OTHER_INCARNATION",
            Self::FutureVersion => "FUTURE_VERSION",
            Self::StaleVersion => "STALE_VERSION",
            Self::UnknownSession => "UNKNOWN_SESSION",
            Self::InFlight => "IN_FLIGHT",
            Self::SequenceWindow => "SEQUENCE_WINDOW",
            Self::QueueFull => "QUEUE_FULL",
            Self::Busy => "INGEST_BUSY",
        }
    }

    /// The gRPC code it is sent with.
    pub fn code(self) -> Code {
        match self {
            Self::Stopping => Code::Unavailable,
            Self::Invalid | Self::SequenceWindow => Code::InvalidArgument,
            Self::OtherIncarnation | Self::FutureVersion | Self::StaleVersion | Self::UnknownSession => Code::FailedPrecondition,
            Self::InFlight | Self::QueueFull | Self::Busy => Code::ResourceExhausted,
        }
    }

    /// What the actor does about it.
    pub fn remedy(self) -> Remedy {
        match self {
            Self::Stopping | Self::UnknownSession => Remedy::Reconnect,
            Self::InFlight | Self::QueueFull | Self::Busy => Remedy::Retry,
            Self::Invalid | Self::OtherIncarnation | Self::FutureVersion | Self::StaleVersion | Self::SequenceWindow => Remedy::Drop,
        }
    }

    /// The status that carries this refusal, with `message` for people.
    pub fn status(self, message: impl Into<String>) -> Status {
        Status::with_error_details(self.code(), message, ErrorDetails::with_error_info(self.reason(), Self::DOMAIN, std::collections::HashMap::new()))
    }

    /// The refusal a status carries, if it carries one of ours.
    pub fn of(status: &Status) -> Option<Self> {
        let info = status.get_details_error_info()?;
        if info.domain != Self::DOMAIN {
            return None;
        }
        Self::ALL.into_iter().find(|r| r.reason() == info.reason)
    }
}

/// What to do after a failed push: the refusal's remedy, or for a status without one (a
/// transport error, an interceptor's refusal) by its code alone.
pub fn remedy(status: &Status) -> Remedy {
    match Refusal::of(status) {
        Some(r) => r.remedy(),
        None => match status.code() {
            Code::ResourceExhausted => Remedy::Retry,
            Code::InvalidArgument | Code::OutOfRange => Remedy::Drop,
            _ => Remedy::Reconnect,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_refusal_round_trips_through_the_status_details() {
        for r in Refusal::ALL {
            let status = r.status("words that may change");
            assert_eq!(status.code(), r.code());
            assert_eq!(Refusal::of(&status), Some(r));
            // Through the wire form: the details ride in `grpc-status-details-bin`.
            let response = status.into_http::<()>();
            let back = Status::from_header_map(response.headers());
            assert_eq!(back.as_ref().and_then(Refusal::of), Some(r), "{r:?}");
        }
    }

    #[test]
    fn remedies_follow_the_reason_not_the_message() {
        let unknown = Refusal::UnknownSession.status("anything at all");
        assert_eq!(remedy(&unknown), Remedy::Reconnect, "same code as a stale version, other remedy");
        assert_eq!(remedy(&Refusal::StaleVersion.status("not registered")), Remedy::Drop, "the message's words do not matter");
        assert_eq!(remedy(&Refusal::QueueFull.status("")), Remedy::Retry);
        assert_eq!(remedy(&Status::unavailable("connection reset")), Remedy::Reconnect);
        assert_eq!(remedy(&Status::resource_exhausted("message too large")), Remedy::Retry);
        assert_eq!(remedy(&Status::invalid_argument("bad")), Remedy::Drop);
        let foreign = Status::with_error_details(Code::FailedPrecondition, "x", ErrorDetails::with_error_info("UNKNOWN_SESSION", "other.domain", std::collections::HashMap::new()));
        assert_eq!(Refusal::of(&foreign), None, "another domain's reasons are not ours");
    }
}
