//! Compiles hemifarm.proto with protox (pure Rust), so no system `protoc` is needed.

fn main() -> Result<(), Box<dyn std::error::Error>> {
    println!("cargo:rerun-if-changed=hemifarm.proto");
    let fds = protox::compile(["hemifarm.proto"], ["."])?;
    // A tile's pixels as `bytes::Bytes`: decoded as a view of the received buffer, not a copy,
    // so a result costs its size once on the coordinator, and a worker's resend is a clone of
    // a handle.
    tonic_prost_build::configure()
        .build_server(true)
        .build_client(true)
        .bytes(".hemifarm.v1.TileResult.pixels")
        .bytes(".hemifarm.v1.TileChunk.data")
        .compile_fds(fds)?;
    Ok(())
}
