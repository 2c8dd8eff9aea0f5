//! hemifarm.v1 gRPC types (placeholder until the farm lands).
