//! Ego4D's and the method authors' `scan_to_intrinsics.json`: read, look up, write back the
//! same layout (same keys, same numbers).

mod common;

use vq3d_colmap::ego4d::intrinsics::{ScanIntrinsicsFile, lookup};

#[test]
fn both_fixture_files_read_and_round_trip() {
    let Some(fx) = common::fixtures("both_fixture_files_read_and_round_trip") else { return };
    for name in ["scan_to_intrinsics_ego4d.json", "scan_to_intrinsics_egoloc.json"] {
        let path = fx.join("ego4d").join(name);
        let file = ScanIntrinsicsFile::read(&path).unwrap();
        let raw: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        let mut entries = 0;
        for (scan, res) in raw.as_object().unwrap() {
            for (key, v) in res.as_object().unwrap() {
                let (w, h) = vq3d_colmap::ego4d::intrinsics::parse_resolution_key(key).unwrap();
                let i = file.lookup(scan, w, h).unwrap();
                assert_eq!(i.colmap_params(), ["f", "cx", "cy", "k1", "k2"].map(|k| v[k].as_f64().unwrap()));
                assert_eq!((i.cx, i.cy), (w as f64 / 2.0, h as f64 / 2.0), "{name} {scan} {key}");
                entries += 1;
            }
        }
        assert!(entries >= 4, "{name}: {entries}");
        // Written back, the JSON is the same value (keys like "('1920', '1080')").
        assert_eq!(file.to_json(), raw, "{name}");
        let dir = tempfile::tempdir().unwrap();
        file.write(&dir.path().join("x.json")).unwrap();
        assert_eq!(ScanIntrinsicsFile::read(&dir.path().join("x.json")).unwrap().scans, file.scans);
    }
    let ego4d = fx.join("ego4d/scan_to_intrinsics_ego4d.json");
    let baker = lookup(&ego4d, "unict_Baker_32", 1920, 1080).unwrap();
    assert_eq!(baker.colmap_params_arg(), "1068.25,960.0,540.0,0.314531,0.220343");
    let e = lookup(&ego4d, "unict_Baker_32", 1440, 1080).unwrap_err().to_string();
    assert!(e.contains("1920x1080") && e.contains("1440x1080"), "{e}");
    let e = lookup(&ego4d, "unict_Baker_33", 1920, 1080).unwrap_err().to_string();
    assert!(e.contains("unict_Baker_32"), "{e}");
}
