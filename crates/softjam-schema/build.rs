//! Compiles `schemas/softjam/v1/*.proto` with protox (no protoc needed), generates the prost
//! types, and keeps the FileDescriptorSet (with every imported file) for the MCAP schema records.

use prost::Message;
use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let root = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR")?).join("../../schemas");
    let dir = root.join("softjam/v1");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "proto"))
        .collect();
    files.sort();
    for f in &files {
        println!("cargo:rerun-if-changed={}", f.display());
    }
    println!("cargo:rerun-if-changed={}", dir.display());
    let rel: Vec<PathBuf> = files
        .iter()
        .map(|f| f.strip_prefix(&root).map(PathBuf::from))
        .collect::<Result<_, _>>()?;
    let fds = protox::compile(&rel, [&root])?;
    let out = PathBuf::from(std::env::var("OUT_DIR")?);
    std::fs::write(out.join("softjam_v1.fds.bin"), fds.encode_to_vec())?;
    prost_build::Config::new().compile_fds(fds)?;
    // Foxglove's PointCloud, for an optional channel that other viewers show as points.
    for f in std::fs::read_dir(root.join("foxglove"))? {
        println!("cargo:rerun-if-changed={}", f?.path().display());
    }
    let fox = protox::compile(["foxglove/PointCloud.proto"], [&root])?;
    std::fs::write(out.join("foxglove_pointcloud.fds.bin"), fox.encode_to_vec())?;
    prost_build::Config::new().compile_fds(fox)?;
    Ok(())
}
