//! Logging setup shared by `hemifarm` and `hemifarm-worker`: tracing to stderr, as text for
//! people or as one JSON object per line for log collectors (`--log-format json`).
//!
//! Events carry their ids as fields (`job`, `tile`, `attempt`, `worker`), so a collector can
//! follow one tile across the coordinator and the workers by `attempt`.

/// How log lines are written.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum LogFormat {
    /// Human-readable lines.
    #[default]
    Text,
    /// One JSON object per line: `timestamp`, `level`, `target`, `fields` (with `message`),
    /// and the enclosing `span`s' fields.
    Json,
}

/// Installs the global subscriber (a second call is a no-op). `RUST_LOG` overrides the
/// default level, info.
pub fn init(format: LogFormat) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let builder = tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr);
    let _ = match format {
        LogFormat::Text => builder.try_init(),
        LogFormat::Json => builder.json().with_current_span(true).with_span_list(false).try_init(),
    };
}
