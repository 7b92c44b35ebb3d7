//! The process signals that stop a `mantm` process (learner, actor or the `train` launcher), so
//! that all stop on the same ones: SIGTERM (what Kubernetes sends before it kills a pod) and
//! Ctrl-C.

/// Which signal asked the process to stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopSignal {
    /// SIGTERM.
    Terminate,
    /// Ctrl-C (SIGINT).
    Interrupt,
}

impl std::fmt::Display for StopSignal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Terminate => "SIGTERM",
            Self::Interrupt => "Ctrl-C",
        })
    }
}

/// Waits for SIGTERM or Ctrl-C and says which came. Where SIGTERM cannot be watched (no signal
/// handler could be installed) only Ctrl-C stops it.
pub async fn stop_signal() -> StopSignal {
    let terminate = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut stream) => {
                stream.recv().await;
            }
            Err(_) => std::future::pending().await,
        }
    };
    tokio::select! {
        _ = terminate => StopSignal::Terminate,
        _ = tokio::signal::ctrl_c() => StopSignal::Interrupt,
    }
}
