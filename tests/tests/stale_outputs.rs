//! A run into a folder an earlier run used leaves nothing of the earlier run that could pass for
//! its own: frame files, summaries, the scene and the recording go, other files stay.

#![allow(clippy::unwrap_used)] // tests: panics are failures
#![cfg(target_os = "linux")]

use std::path::Path;
use std::process::Command;
use testkit::harness::*;

fn run(file: &Path) -> String {
    let o = Command::new(bin("launch"))
        .arg("run")
        .arg(file)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "{text}");
    text
}

fn launch_file(dir: &Path, steps: u64, geometry_args: &str) -> std::path::PathBuf {
    let file = dir.join(format!("l{steps}.toml"));
    std::fs::write(
        &file,
        format!(
            "[run]\nscenario = {:?}\nsteps = {steps}\nout = {:?}\n\n[physics]\nbin = \"physics-node\"\n\n[topology]\nbin = \"topology-node\"\n\n[geometry]\nbin = \"geometry-node\"\nargs = [{geometry_args}]\n",
            scenarios().join("small.toml").canonicalize().unwrap(),
            dir.join("out"),
        ),
    )
    .unwrap();
    file
}

fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn a_rerun_into_a_used_folder_leaves_nothing_stale() {
    stage_bins();
    let dir = temp_dir("stale");
    let cleanup = Cleanup::folder(dir.clone());
    let out = dir.join("out");
    // The first run: 420 steps, a mesh and a picture per frame, a scene MCAP.
    run(&launch_file(
        &dir,
        420,
        r#""--glb", "--png-every", "1", "--mcap", "scene.mcap""#,
    ));
    assert!(out.join("frame_000420.glb").is_file());
    assert!(out.join("scene.mcap").is_file());
    // What a geometry node killed mid-write leaves, and a file of the user's.
    std::fs::write(out.join(".scene.mcap.99999.tmp"), b"half").unwrap();
    std::fs::write(out.join("notes.txt"), b"mine").unwrap();
    // And what a launcher killed while it deleted an earlier run's files leaves.
    std::fs::create_dir(out.join(".stale-99999")).unwrap();
    std::fs::write(out.join(".stale-99999").join("0-frame_000021.png"), b"old").unwrap();
    // A folder of the user's that only looks alike stays.
    std::fs::create_dir(out.join(".stale-mine")).unwrap();
    // The second run: 210 steps, pictures only.
    let said = run(&launch_file(&dir, 210, r#""--png-every", "1""#));
    assert!(said.contains("launch: removed "), "{said}");
    let left = names(&out);
    for name in &left {
        assert!(
            !name.ends_with(".glb") && !name.ends_with(".tmp"),
            "{left:?}"
        );
        if let Some(step) = name
            .strip_prefix("frame_")
            .and_then(|n| n.strip_suffix(".png"))
        {
            assert!(step.parse::<u64>().unwrap() <= 210, "{left:?}");
        }
    }
    assert!(!out.join("scene.mcap").exists(), "{left:?}");
    assert!(out.join("frame_000210.png").is_file(), "{left:?}");
    assert_eq!(std::fs::read(out.join("notes.txt")).unwrap(), b"mine");
    // The earlier run's files were moved aside and deleted there, the folder with them.
    assert!(
        !left
            .iter()
            .any(|n| n.starts_with(".stale-") && n != ".stale-mine"),
        "{left:?}"
    );
    assert!(out.join(".stale-mine").is_dir(), "{left:?}");
    drop(cleanup);
}
