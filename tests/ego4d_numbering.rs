//! Ego4D numbering against the real VQ metadata: for every response-track box, visual crop and
//! query of `vq_val_vq3d.json`, the clip frame computed from its canonical-video frame and the
//! clip's metadata (`ClipMeta::clip_frame`) is the annotated clip frame, and back.

mod common;

use vq3d_colmap::pipeline::frames::ClipMeta;

#[test]
fn every_annotated_video_frame_maps_to_its_clip_frame() {
    let Some(fx) = common::fixtures("every_annotated_video_frame_maps_to_its_clip_frame") else { return };
    let path = fx.join("ego4d/vq_val_vq3d.json");
    let metas = ClipMeta::read_all(&path, None).unwrap();
    let root: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let (mut boxes, mut queries, mut crops, mut clips) = (0usize, 0usize, 0usize, 0usize);
    let mut wrong = Vec::new();
    let mut check = |meta: &ClipMeta, what: String, video_frame: u64, clip_frame: u64| {
        match meta.clip_frame(video_frame) {
            Ok(c) if c == clip_frame => {}
            other => wrong.push(format!("{what}: video frame {video_frame} → {other:?}, annotated {clip_frame}")),
        }
        if meta.video_frame(clip_frame) != video_frame {
            wrong.push(format!("{what}: clip frame {clip_frame} → video frame {}", meta.video_frame(clip_frame)));
        }
        if clip_frame >= meta.num_clip_frames() {
            wrong.push(format!("{what}: clip frame {clip_frame} ≥ {} clip frames", meta.num_clip_frames()));
        }
    };
    for video in root["videos"].as_array().unwrap() {
        for clip in video["clips"].as_array().unwrap() {
            let uid = clip["clip_uid"].as_str().unwrap();
            let meta = metas.iter().find(|m| m.clip_uid == uid).expect("clip read");
            assert_eq!(ClipMeta::read(&path, uid, None).unwrap(), *meta);
            assert_eq!(meta.step(), 6, "{uid}: 30 fps canonical → 5 fps clip");
            clips += 1;
            for ann in clip["annotations"].as_array().unwrap() {
                for (qid, q) in ann["query_sets"].as_object().unwrap() {
                    let n = |v: &serde_json::Value| v.as_u64().unwrap();
                    queries += 1;
                    check(meta, format!("{uid} q{qid} query"), n(&q["query_video_frame"]), n(&q["query_frame"]));
                    if q["visual_crop"].is_object() {
                        crops += 1;
                        let vc = &q["visual_crop"];
                        check(meta, format!("{uid} q{qid} crop"), n(&vc["video_frame_number"]), n(&vc["frame_number"]));
                    }
                    for b in q["response_track"].as_array().unwrap() {
                        boxes += 1;
                        check(meta, format!("{uid} q{qid} box"), n(&b["video_frame_number"]), n(&b["frame_number"]));
                    }
                }
            }
        }
    }
    println!("checked {clips} clips: {boxes} response-track boxes, {queries} queries, {crops} visual crops");
    assert!(wrong.is_empty(), "{} mismatches, e.g. {:?}", wrong.len(), &wrong[..wrong.len().min(5)]);
    assert_eq!(clips, metas.len());
    assert_eq!((clips, boxes, queries, crops), (44, 3781, 228, 228));
}

#[test]
fn a_frame_off_the_clip_grid_is_an_error() {
    let Some(fx) = common::fixtures("a_frame_off_the_clip_grid_is_an_error") else { return };
    let path = fx.join("ego4d/vq_val_vq3d.json");
    let meta = ClipMeta::read(&path, "1839af1c-6999-4bc4-87f7-550dd9be4b91", None).unwrap();
    assert_eq!(meta.clip_frame(59166).unwrap(), 861); // the published query frame
    assert!(meta.clip_frame(59167).is_err());
    assert!(meta.clip_frame(meta.video_start_frame - 6).is_err());
    let e = ClipMeta::read(&path, "no-such-clip", None).unwrap_err().to_string();
    assert!(e.contains("no-such-clip") && e.contains("vq_val_vq3d.json"), "{e}");
}
