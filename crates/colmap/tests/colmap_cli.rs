//! Models written by planeforge are read back identically by COLMAP itself (`colmap
//! model_converter`), and models COLMAP writes from them are read back identically by planeforge.
//!
//! Needs the `colmap` program (Debian package `colmap`; `$COLMAP` overrides the path). Without it
//! the test prints a note and passes, except under CI (`CI` set), where a missing program fails.
mod common;
use common::{data, first_difference, synthetic};
use planeforge_colmap::Reconstruction;
use std::path::{Path, PathBuf};
use std::process::Command;

fn colmap() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("COLMAP") {
        return Some(PathBuf::from(p));
    }
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path).map(|d| d.join("colmap")).find(|p| p.is_file())
}

fn program() -> Option<PathBuf> {
    match colmap() {
        Some(p) => Some(p),
        None if std::env::var_os("CI").is_some() => {
            panic!("`colmap` is not on PATH, and CI is set: install the Debian package `colmap`")
        }
        None => {
            eprintln!("note: skipping the COLMAP interoperability test: `colmap` is not on PATH");
            None
        }
    }
}

fn convert(colmap: &Path, input: &Path, output: &Path, kind: &str) {
    std::fs::create_dir_all(output).unwrap();
    let out = Command::new(colmap)
        .arg("model_converter")
        .arg("--input_path")
        .arg(input)
        .arg("--output_path")
        .arg(output)
        .arg("--output_type")
        .arg(kind)
        .env("QT_QPA_PLATFORM", "offscreen")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "colmap model_converter failed: {}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Everything must come back bit for bit, except that COLMAP re-normalises quaternions on reading
/// (a change of at most an ulp or two on a unit quaternion).
fn check(rec: &Reconstruction, colmap: &Path) {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // planeforge binary → COLMAP text → planeforge.
    rec.write_binary(&d.join("ours-bin")).unwrap();
    convert(colmap, &d.join("ours-bin"), &d.join("colmap-txt"), "TXT");
    let back = Reconstruction::read_text(&d.join("colmap-txt")).unwrap();
    assert_eq!(first_difference(&back, rec, 1e-15), None, "planeforge binary → COLMAP TXT");
    // planeforge text → COLMAP binary → planeforge.
    rec.write_text(&d.join("ours-txt")).unwrap();
    convert(colmap, &d.join("ours-txt"), &d.join("colmap-bin"), "BIN");
    let back = Reconstruction::read_binary(&d.join("colmap-bin")).unwrap();
    assert_eq!(first_difference(&back, rec, 1e-15), None, "planeforge text → COLMAP BIN");
}

#[test]
fn colmap_reads_what_planeforge_writes() {
    let Some(colmap) = program() else { return };
    check(&Reconstruction::read(&data().join("colmap/sparse/0")).unwrap(), &colmap);
    // Every model COLMAP 3.8 knows (ids 0-10), odd names and values.
    check(&synthetic(0..=10), &colmap);
}
