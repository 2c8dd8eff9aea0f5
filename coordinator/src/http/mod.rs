//! The HTTP side of the coordinator.
//!
//! - [`jobs`]: submit, watch, fetch and manage jobs; list workers.
//! - [`ops`]: `/metrics`, farm-wide events, re-prioritising.
//! - [`dashboard`]: the embedded web dashboard.
//! - [`openapi`]: the OpenAPI document.

pub mod dashboard;
pub mod jobs;
pub mod openapi;
pub mod ops;
#[cfg(test)]
mod tests;
