//! The outputs of a run written on their two threads ([`OutputThread`]) against the same outputs
//! written in the calling thread ([`Outputs`]): the same bytes, and on a failure of either half,
//! no scene that looks finished.

#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test

use geometry_node::Affectation;
use geometry_node::mesh::Mesh;
use geometry_node::output::{OutputFigures, OutputOptions, OutputThread, Outputs};
use geometry_node::render::RenderOptions;
use geometry_node::scene::{FrameInfo, SceneCompression};
use geometry_node::views::View;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use testkit::fixtures::BoxModel;

/// A fresh folder of this test binary's own (removed first, so a failed run leaves nothing in
/// the way of the next).
fn out_dir(name: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join("geometry-node-outputs")
        .join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Three frames of a small block: intact, split in two and drifting apart.
fn frames() -> Vec<(Mesh, FrameInfo)> {
    frames_of(3)
}

/// `n` frames of a small block: intact, then split in two and drifting apart.
fn frames_of(n: u64) -> Vec<(Mesh, FrameInfo)> {
    let b = BoxModel::new(5, 3, 2, 0.01);
    let mut a = Affectation::new();
    (0..n)
        .map(|i| {
            let gap = 0.002 * i as f32;
            let positions = b.positions_with(|e, [x, y, z]| {
                if b.cell(e)[0] >= 2 {
                    [x + gap, y, z]
                } else {
                    [x, y, z]
                }
            });
            let faces = if i == 0 {
                b.intact_faces()
            } else {
                b.split_plane_faces(2)
            };
            let mesh = a.build(&faces, &positions).unwrap().clone();
            let info = FrameInfo {
                step: 21 * i,
                sim_time: 0.02 * i as f64,
                split_events: i,
            };
            (mesh, info)
        })
        .collect()
}

fn options(dir: &Path) -> OutputOptions {
    OutputOptions {
        dir: dir.to_owned(),
        glb: true,
        ply: true,
        obj: true,
        png_every: 2,
        mcap: Some(PathBuf::from("scene.mcap")),
        mcap_compression: SceneCompression::default(),
        view: View::Geometry,
        render: RenderOptions {
            width: 160,
            height: 120,
            supersample: 1,
        },
        animation: None,
    }
}

/// Every file of `dir` (not its folders) by name, with its bytes.
fn files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap())
        .filter(|e| e.file_type().unwrap().is_file())
        .map(|e| {
            (
                e.file_name().to_string_lossy().into_owned(),
                std::fs::read(e.path()).unwrap(),
            )
        })
        .collect()
}

/// Writes `frames` with the outputs of `options` into `dirs[0]` in the calling thread
/// ([`Outputs`]) and into `dirs[1]` on the two threads ([`OutputThread`]); their figures.
fn write_both(
    frames: &[(Mesh, FrameInfo)],
    dirs: [&Path; 2],
    options: impl Fn(&Path) -> OutputOptions,
) -> (OutputFigures, OutputFigures) {
    let mut outputs = Outputs::open(options(dirs[0]), "test", None).unwrap();
    for (mesh, info) in frames {
        outputs.frame(mesh, info, None, &mesh.digest()).unwrap();
    }
    let a = outputs.finish(frames.last().map(|f| &f.0), true).unwrap();
    let mut thread = OutputThread::open(options(dirs[1]), "test", None).unwrap();
    for (mesh, info) in frames {
        thread.frame(mesh, info, None, &mesh.digest()).unwrap();
    }
    (a, thread.finish(true).unwrap())
}

#[test]
fn the_two_threads_write_the_bytes_the_calling_thread_writes() {
    let frames = frames();
    let (one, two) = (out_dir("one-thread"), out_dir("two-threads"));
    let (a, b) = write_both(&frames, [&one, &two], options);
    let (fa, fb) = (files(&one), files(&two));
    // 3 glb, ply, obj and mtl; pictures of frames 0 and 2 (the last); the scene.
    assert_eq!(fa.len(), 3 * 4 + 2 + 1, "{:?}", fa.keys());
    assert_eq!(fa, fb);
    assert_eq!((a.frames, a.pictures), (3, 2));
    assert_eq!(
        (b.frames, b.pictures, b.mcap_bytes),
        (a.frames, a.pictures, a.mcap_bytes)
    );
    assert!(a.mcap_bytes > 0);
    assert_eq!(
        b.last_picture.as_deref().and_then(Path::file_name),
        a.last_picture.as_deref().and_then(Path::file_name)
    );
    for d in [one, two] {
        std::fs::remove_dir_all(d).unwrap();
    }
}

#[test]
fn frames_without_files_are_counted_and_the_last_still_gets_its_picture() {
    // Only pictures, every 3rd frame: frames 1, 2 and 4 write no file, so the files thread is not
    // sent them; the last (4) still gets its picture, of its own mesh.
    let frames = frames_of(5);
    let only_pictures = |dir: &Path| OutputOptions {
        glb: false,
        ply: false,
        obj: false,
        png_every: 3,
        ..options(dir)
    };
    let (one, two) = (out_dir("one-thread-skips"), out_dir("two-threads-skips"));
    let (a, b) = write_both(&frames, [&one, &two], only_pictures);
    let (fa, fb) = (files(&one), files(&two));
    let names: Vec<_> = fa.keys().map(String::as_str).collect();
    assert_eq!(
        names,
        [
            "frame_000000.png",
            "frame_000063.png",
            "frame_000084.png",
            "scene.mcap"
        ]
    );
    assert_eq!(fa, fb);
    assert_eq!((a.frames, a.pictures), (5, 3));
    assert_eq!((b.frames, b.pictures), (a.frames, a.pictures));
    assert_eq!(
        b.last_picture.as_deref().and_then(Path::file_name),
        Some(std::ffi::OsStr::new("frame_000084.png"))
    );
    for d in [one, two] {
        std::fs::remove_dir_all(d).unwrap();
    }
}

/// A picture that cannot be written fails the run, and the scene written beside it on the other
/// thread is not finished: neither the MCAP nor its temporary file is left.
#[test]
fn a_failed_picture_leaves_no_finished_scene() {
    let frames = frames();
    let dir = out_dir("failed-picture");
    // A folder where frame 2's picture (the last frame's) would go.
    std::fs::create_dir_all(dir.join("frame_000042.png")).unwrap();
    let mut thread = OutputThread::open(options(&dir), "test", None).unwrap();
    let mut failed = None;
    for (mesh, info) in &frames {
        if let Err(e) = thread.frame(mesh, info, None, &mesh.digest()) {
            failed = Some(e);
            break;
        }
    }
    let err = match failed {
        Some(e) => e,
        None => thread
            .finish(true)
            .expect_err("the picture cannot be written"),
    };
    assert!(
        err.to_string().contains("frame_000042.png"),
        "the error names the file: {err}"
    );
    let left: Vec<String> = files(&dir)
        .into_keys()
        .filter(|n| n.contains("mcap"))
        .collect();
    assert!(left.is_empty(), "{left:?}");
    std::fs::remove_dir_all(dir).unwrap();
}
