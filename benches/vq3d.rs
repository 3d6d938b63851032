//! Benchmark: 1,000 VQ3D queries localized (median depth in the box of the latest posed track
//! frame, unprojection, world and query-frame vectors written into the annotations) and then
//! scored under both conventions, with every depth map already in memory. Target: ≤ 50 ms.
//! Run with `cargo bench --bench vq3d` (`VQ3D_BENCH_SPLIT=1` also prints localize and
//! evaluate separately). Wall time and this thread's CPU time are both printed: on a machine
//! shared with other work the wall time includes their share of the cores.

use std::collections::HashMap;
use std::time::{Duration, Instant};

use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use serde_json::{Value, json};
use vq3d_colmap::colmap::camera_models::CameraModel;
use vq3d_colmap::colmap::model::Camera;
use vq3d_colmap::geometry::Rigid3;
use vq3d_colmap::poses::{FramePose, PoseTable};
use vq3d_colmap::vq3d::annotations::AnnotationFile;
use vq3d_colmap::vq3d::depth::{DepthMap, DepthStore};
use vq3d_colmap::vq3d::localize::{ClipData, FrameChoice, Options, localize_annotations};
use vq3d_colmap::vq3d::metrics::{Convention, evaluate};
use vq3d_colmap::vq3d::tracks::Predictions;

const FRAMES: usize = 100;
const QUERIES: usize = 1000;
const W: usize = 320;
const H: usize = 240;
const TARGET: Duration = Duration::from_millis(50);

fn pose(i: usize) -> Rigid3 {
    let th = i as f64 * 0.05;
    let f = Vector3::new(th.cos(), th.sin(), -0.1).normalize();
    let r = f.cross(&Vector3::z()).normalize();
    let d = f.cross(&r);
    let q = UnitQuaternion::from_matrix(&Matrix3::from_rows(&[r.transpose(), d.transpose(), f.transpose()]));
    let c = Vector3::new(0.5 * th.cos(), 0.5 * th.sin(), 1.5);
    Rigid3::new(q, -(q * c))
}

/// CPU time of this thread (not inflated by other processes competing for the cores).
fn thread_cpu() -> Duration {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: `ts` is a valid out-pointer for clock_gettime.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    Duration::new(ts.tv_sec as u64, ts.tv_nsec as u32)
}

fn main() {
    let camera = Camera {
        id: 1,
        model: CameraModel::RadialFisheye,
        width: W as u64,
        height: H as u64,
        params: vec![170.0, 160.0, 120.0, 0.3, 0.2],
    };
    let mut poses = PoseTable::with_len(FRAMES);
    for i in 0..FRAMES {
        poses.set(i, FramePose { cam_from_world: pose(i), good: i % 7 != 3, source: "bench".into() });
    }
    let mut maps = HashMap::new();
    for f in 0..FRAMES {
        let data = (0..W * H).map(|k| 1.0 + ((k * 7919 + f * 104729) % 5000) as f32 / 1000.0).collect();
        maps.insert(f, DepthMap { width: W, height: H, data });
    }
    // 1,000 queries, each with a 10-frame track of 24×24 px boxes.
    let mut sets = serde_json::Map::new();
    let (mut uids, mut tracks) = (Vec::new(), Vec::new());
    for k in 0..QUERIES {
        let c = [(k % 17) as f64 * 0.3 - 2.0, (k % 13) as f64 * 0.3 - 2.0, 0.8];
        let b = json!({"position": {"x": c[0], "y": c[1], "z": c[2]}, "rotation": {"x": 0.0, "y": 0.0, "z": 0.0},
                       "dimension": {"x": 0.2, "y": 0.2, "z": 0.2}});
        let uid = format!("val_{k:010}");
        sets.insert(
            format!("{k}"),
            json!({"object_title": "thing", "query_frame": (k * 31) % FRAMES, "dataset_uid": uid,
                   "3d_annotation_1": b, "3d_annotation_2": b}),
        );
        let start = (k * 13) % (FRAMES - 10);
        let boxes: Vec<Value> = (0..10)
            .map(|j| {
                let x = ((k * 37 + j * 11) % (W - 30)) as f64;
                let y = ((k * 53 + j * 7) % (H - 30)) as f64;
                json!({"fno": start + j, "x1": x, "x2": x + 24.0, "y1": y, "y2": y + 24.0, "score": 0.9})
            })
            .collect();
        uids.push(uid);
        tracks.push(json!([{"bboxes": boxes, "score": 1.0}]));
    }
    let text = json!({"videos": [{"video_uid": "v", "scan_uid": "s", "clips": [{"clip_uid": "c",
        "annotations": [{"query_sets": sets}]}]}]})
    .to_string();
    let file = AnnotationFile::parse(&text).unwrap();
    let preds = Predictions::from_value(&json!({"dataset_uids": uids, "predicted_response_track": tracks})).unwrap();

    for frame in [FrameChoice::Last, FrameChoice::Mean] {
        let opts = Options { frame, ..Options::default() };
        let mut times = Vec::new();
        let mut cpu = Vec::new();
        let mut answered = 0;
        for _ in 0..7 {
            let mut f = file.clone();
            // Depth maps at the frame size already: no file reads or resizes are timed.
            let mut store = Some(DepthStore::from_maps(maps.clone()));
            let t = Instant::now();
            let c = thread_cpu();
            let s = localize_annotations(&mut f, &preds, None, &opts, |_, _| {
                Ok(Ok(ClipData { poses: poses.clone(), camera: camera.clone(), depth: store.take(), sfm: None }))
            })
            .unwrap();
            let tl = t.elapsed();
            let e1 = evaluate(&f, Convention::Ego4d).unwrap();
            let te = t.elapsed() - tl;
            if std::env::var("VQ3D_BENCH_SPLIT").is_ok() {
                eprintln!(
                    "localize {:.2} ms, evaluate(ego4d) {:.2} ms",
                    tl.as_secs_f64() * 1e3,
                    te.as_secs_f64() * 1e3
                );
            }
            let e2 = evaluate(&f, Convention::Egoloc).unwrap();
            times.push(t.elapsed());
            cpu.push(thread_cpu() - c);
            answered = s.answered;
            assert_eq!(e1.scores.total, QUERIES);
            assert_eq!(e2.scores.with_estimate, s.answered);
        }
        times.sort();
        cpu.sort();
        let med = times[times.len() / 2];
        let cmed = cpu[cpu.len() / 2];
        println!(
            "vq3d bench ({frame:?}): {QUERIES} queries ({answered} answered) localized + scored twice: \
             wall {:.2} ms (median of 7, best {:.2}), thread CPU {:.2} ms (median) — target {} ms, \
             ratio wall {:.3} / CPU {:.3} ({})",
            med.as_secs_f64() * 1e3,
            times[0].as_secs_f64() * 1e3,
            cmed.as_secs_f64() * 1e3,
            TARGET.as_millis(),
            med.as_secs_f64() / TARGET.as_secs_f64(),
            cmed.as_secs_f64() / TARGET.as_secs_f64(),
            if med <= TARGET {
                "meets the target"
            } else if cmed <= TARGET {
                "meets it in CPU time; the wall time includes other processes on this machine"
            } else {
                "MISSES the target"
            }
        );
    }
}
