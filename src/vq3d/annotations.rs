//! The Ego4D VQ3D annotation layout (`vq3d_val.json`, results files, the test template):
//! `videos[] → clips[] → annotations[] → query_sets{"1": {...}}`. Every key we do not know is
//! kept, so a file read and written again only gains the keys we add; the order of the query
//! sets is kept as in the file (the evaluation walks them in file order, as Ego4D's does).
//!
//! Frames: the annotation frame is the one `3d_annotation_*` and `gt_3d_vec_world_*` are given
//! in; the world (Matterport scan) frame of the poses is the annotation frame turned by
//! Rz(−90°), Ego4D's `Rz_90`: (x, y, z) → (y, −x, z). The `mp_*` keys are in that world frame.

use std::path::Path;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};

#[derive(Debug, thiserror::Error)]
pub enum AnnotationError {
    /// The file cannot be read or is not the annotation layout.
    #[error(transparent)]
    File(#[from] crate::io_util::FileError),
    #[error("{query}: {msg}")]
    Query { query: String, msg: String },
}

/// A map that keeps its keys in file order (query sets are walked in that order).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct OrderedMap<V>(pub Vec<(String, V)>);

impl<V> OrderedMap<V> {
    pub fn get(&self, key: &str) -> Option<&V> {
        self.0.iter().find(|(k, _)| k == key).map(|(_, v)| v)
    }
    pub fn iter(&self) -> impl Iterator<Item = (&String, &V)> {
        self.0.iter().map(|(k, v)| (k, v))
    }
    pub fn iter_mut(&mut self) -> impl Iterator<Item = (&String, &mut V)> {
        self.0.iter_mut().map(|(k, v)| (&*k, v))
    }
    pub fn len(&self) -> usize {
        self.0.len()
    }
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
}

impl<V: Serialize> Serialize for OrderedMap<V> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut m = s.serialize_map(Some(self.0.len()))?;
        for (k, v) in &self.0 {
            m.serialize_entry(k, v)?;
        }
        m.end()
    }
}

impl<'de, V: Deserialize<'de>> Deserialize<'de> for OrderedMap<V> {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Visit<V>(std::marker::PhantomData<V>);
        impl<'de, V: Deserialize<'de>> serde::de::Visitor<'de> for Visit<V> {
            type Value = OrderedMap<V>;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a JSON object")
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(self, mut a: A) -> Result<Self::Value, A::Error> {
                let mut out = Vec::new();
                while let Some((k, v)) = a.next_entry::<String, V>()? {
                    out.push((k, v));
                }
                Ok(OrderedMap(out))
            }
        }
        d.deserialize_map(Visit(std::marker::PhantomData))
    }
}

/// One query set: all its keys, as in the file.
pub type QuerySet = Map<String, Value>;

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Annotation {
    /// `None` for the empty `{}` annotations Ego4D's files contain.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub query_sets: Option<OrderedMap<QuerySet>>,
    #[serde(flatten)]
    pub extra: Map<String, Value>,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Clip {
    pub clip_uid: String,
    #[serde(default)]
    pub annotations: Vec<Annotation>,
    #[serde(flatten)]
    pub extra: Map<String, Value>,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Video {
    pub video_uid: String,
    #[serde(default)]
    pub clips: Vec<Clip>,
    #[serde(flatten)]
    pub extra: Map<String, Value>,
}

/// A whole VQ3D annotation / results file.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct AnnotationFile {
    pub videos: Vec<Video>,
    #[serde(flatten)]
    pub extra: Map<String, Value>,
}

/// Where a query set sits in the file.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
pub struct QueryKey {
    pub video_uid: String,
    pub clip_uid: String,
    /// Index in the clip's `annotations` list (Ego4D's `ai`).
    pub ai: usize,
    pub qset_id: String,
}

impl std::fmt::Display for QueryKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "video {} clip {} annotation {} query set {}", self.video_uid, self.clip_uid, self.ai, self.qset_id)
    }
}

impl AnnotationFile {
    pub fn read(path: &Path) -> Result<Self, AnnotationError> {
        use crate::io_util::FileError;
        let text = std::fs::read_to_string(path).map_err(FileError::io(path))?;
        Ok(Self::parse(&text).map_err(|msg| FileError::format(path, msg))?)
    }

    pub fn parse(text: &str) -> Result<Self, String> {
        serde_json::from_str(text)
            .map_err(|e| format!("not a VQ3D annotation file (videos[] → clips[] → annotations[] → query_sets): {e}"))
    }

    pub fn write(&self, path: &Path) -> std::io::Result<()> {
        crate::io_util::write_atomic(path, |w| {
            serde_json::to_writer(&mut *w, self).map_err(std::io::Error::other)?;
            std::io::Write::write_all(w, b"\n")
        })
    }

    /// Every query set in file order, with its key and the video's `scan_uid` if any.
    pub fn queries(&self) -> impl Iterator<Item = (QueryKey, &QuerySet)> {
        self.videos.iter().flat_map(|v| {
            v.clips.iter().flat_map(move |c| {
                c.annotations.iter().enumerate().flat_map(move |(ai, a)| {
                    a.query_sets.iter().flat_map(move |qs| {
                        qs.iter().map(move |(id, q)| {
                            (
                                QueryKey {
                                    video_uid: v.video_uid.clone(),
                                    clip_uid: c.clip_uid.clone(),
                                    ai,
                                    qset_id: id.clone(),
                                },
                                q,
                            )
                        })
                    })
                })
            })
        })
    }

    /// Visits every query set mutably, in file order.
    pub fn for_each_query_mut<E>(
        &mut self,
        mut f: impl FnMut(&QueryKey, Option<&str>, &mut QuerySet) -> Result<(), E>,
    ) -> Result<(), E> {
        for v in &mut self.videos {
            let scan = v.extra.get("scan_uid").and_then(Value::as_str).map(str::to_string);
            for c in &mut v.clips {
                for (ai, a) in c.annotations.iter_mut().enumerate() {
                    let Some(qs) = a.query_sets.as_mut() else { continue };
                    for (id, q) in qs.iter_mut() {
                        let key = QueryKey {
                            video_uid: v.video_uid.clone(),
                            clip_uid: c.clip_uid.clone(),
                            ai,
                            qset_id: id.clone(),
                        };
                        f(&key, scan.as_deref(), q)?;
                    }
                }
            }
        }
        Ok(())
    }

    pub fn num_queries(&self) -> usize {
        self.queries().count()
    }
}

/// An Ego4D 3D box annotation: centre, sizes and Euler angles (radians) in the annotation frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Box3 {
    pub center: Vector3<f64>,
    pub sizes: Vector3<f64>,
    pub rotation: Vector3<f64>,
}

fn xyz(v: &Value, what: &str) -> Result<Vector3<f64>, String> {
    let get = |k: &str| {
        v.get(k).and_then(Value::as_f64).ok_or_else(|| format!("{what}.{k}: expected a number, found {:?}", v.get(k)))
    };
    Ok(Vector3::new(get("x")?, get("y")?, get("z")?))
}

impl Box3 {
    /// Reads `3d_annotation_w = {position, rotation, dimension}`.
    pub fn from_json(v: &Value) -> Result<Self, String> {
        Ok(Box3 {
            center: xyz(v.get("position").ok_or("no 'position'")?, "position")?,
            sizes: xyz(v.get("dimension").ok_or("no 'dimension'")?, "dimension")?,
            rotation: xyz(v.get("rotation").ok_or("no 'rotation'")?, "rotation")?,
        })
    }

    /// Euclidean length of the box diagonal, summed as numpy's `sqrt(sum(sizes**2))`.
    pub fn diagonal(&self) -> f64 {
        let s = &self.sizes;
        (0.0 + s.x * s.x + s.y * s.y + s.z * s.z).sqrt()
    }

    /// The full transform of Ego4D's `BoundingBox.get_transformation_matrix`:
    /// `Rz_90 · Tr · Ry · Rz · Rx`, multiplied in that order as 4×4 matrices.
    pub fn transformation_matrix(&self) -> [[f64; 4]; 4] {
        let r = &self.rotation;
        let c = &self.center;
        let rx = [
            [1.0, 0.0, 0.0, 0.0],
            [0.0, r.x.cos(), -r.x.sin(), 0.0],
            [0.0, r.x.sin(), r.x.cos(), 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ];
        let ry = [
            [r.y.cos(), 0.0, r.y.sin(), 0.0],
            [0.0, 1.0, 0.0, 0.0],
            [-r.y.sin(), 0.0, r.y.cos(), 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ];
        let rz = [
            [r.z.cos(), -r.z.sin(), 0.0, 0.0],
            [r.z.sin(), r.z.cos(), 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ];
        let tr = [[1.0, 0.0, 0.0, c.x], [0.0, 1.0, 0.0, c.y], [0.0, 0.0, 1.0, c.z], [0.0, 0.0, 0.0, 1.0]];
        mat4_mul(&rz_90_4(), &mat4_mul(&tr, &mat4_mul(&ry, &mat4_mul(&rz, &rx))))
    }

    /// The eight corners in the world frame (Ego4D's `build_box`, same corner order).
    pub fn corners_world(&self) -> [[f64; 4]; 8] {
        let t = self.transformation_matrix();
        let h = self.sizes / 2.0;
        let signs: [[f64; 3]; 8] = [
            [-1.0, -1.0, -1.0],
            [-1.0, -1.0, 1.0],
            [-1.0, 1.0, -1.0],
            [-1.0, 1.0, 1.0],
            [1.0, 1.0, 1.0],
            [1.0, 1.0, -1.0],
            [1.0, -1.0, 1.0],
            [1.0, -1.0, -1.0],
        ];
        signs.map(|s| {
            let v = [0.0 + s[0] * h.x, 0.0 + s[1] * h.y, 0.0 + s[2] * h.z, 1.0];
            mat4_vec(&t, &v)
        })
    }

    /// The authors' Matterport-frame centre (EgoLoc's `BoundingBox.mp_center`): the middle of
    /// the axis-aligned bounds of the turned corners.
    pub fn mp_center(&self) -> Vector3<f64> {
        let cs = self.corners_world();
        let mut out = [0.0; 3];
        for (i, o) in out.iter_mut().enumerate() {
            let lo = cs.iter().map(|c| c[i]).fold(f64::INFINITY, f64::min);
            let hi = cs.iter().map(|c| c[i]).fold(f64::NEG_INFINITY, f64::max);
            *o = (lo + hi) / 2.0;
        }
        Vector3::from(out)
    }
}

/// Ego4D's `Rz_90` (a turn by −90° about z) as the 4×4 it is in their code, with
/// `cos(−π/2)` = 6.1e-17 rather than 0.
pub fn rz_90_4() -> [[f64; 4]; 4] {
    let a = -std::f64::consts::FRAC_PI_2;
    [[a.cos(), -a.sin(), 0.0, 0.0], [a.sin(), a.cos(), 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
}

/// Annotation frame → world (Matterport) frame, exactly: (x, y, z) → (y, −x, z).
pub fn annotation_to_world(v: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(v.y, -v.x, v.z)
}

/// World (Matterport) frame → annotation frame, exactly: (x, y, z) → (−y, x, z).
pub fn world_to_annotation(v: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(-v.y, v.x, v.z)
}

pub fn mat4_mul(a: &[[f64; 4]; 4], b: &[[f64; 4]; 4]) -> [[f64; 4]; 4] {
    let mut out = [[0.0; 4]; 4];
    for i in 0..4 {
        for j in 0..4 {
            let mut s = 0.0;
            for k in 0..4 {
                s += a[i][k] * b[k][j];
            }
            out[i][j] = s;
        }
    }
    out
}

pub fn mat4_vec(a: &[[f64; 4]; 4], v: &[f64; 4]) -> [f64; 4] {
    let mut out = [0.0; 4];
    for i in 0..4 {
        let mut s = 0.0;
        for k in 0..4 {
            s += a[i][k] * v[k];
        }
        out[i] = s;
    }
    out
}

/// A 3-vector stored under `key`: `Ok(None)` when the key is absent or null.
pub fn vec3(q: &QuerySet, key: &str) -> Result<Option<Vector3<f64>>, String> {
    match q.get(key) {
        None | Some(Value::Null) => Ok(None),
        Some(Value::Array(a)) if a.len() == 3 => {
            let mut out = [0.0; 3];
            for (o, x) in out.iter_mut().zip(a) {
                *o = x.as_f64().ok_or_else(|| format!("'{key}': expected 3 numbers, found {x}"))?;
            }
            Ok(Some(Vector3::from(out)))
        }
        Some(v) => Err(format!("'{key}': expected [x, y, z], found {v}")),
    }
}

pub fn vec3_value(v: &Vector3<f64>) -> Value {
    Value::from(vec![v.x, v.y, v.z])
}

/// The box `3d_annotation_{w}` of a query set.
pub fn box3(q: &QuerySet, w: u8) -> Result<Box3, String> {
    let key = format!("3d_annotation_{w}");
    let v = q.get(&key).ok_or_else(|| format!("no '{key}'"))?;
    Box3::from_json(v).map_err(|e| format!("'{key}': {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_query_order_and_unknown_keys() {
        let text = r#"{"version":"1","videos":[{"video_uid":"v","scan_uid":"s","clips":[{"clip_uid":"c",
            "annotations":[{}, {"query_sets":{"3":{"a":1},"1":{"b":2}},"annotation_uid":"u"}]}]}]}"#;
        let f = AnnotationFile::parse(text).unwrap();
        let ids: Vec<_> = f.queries().map(|(k, _)| (k.ai, k.qset_id)).collect();
        assert_eq!(ids, vec![(1, "3".to_string()), (1, "1".to_string())]);
        let back = serde_json::to_string(&f).unwrap();
        assert!(back.contains(r#""query_sets":{"3":{"a":1},"1":{"b":2}}"#), "{back}");
        assert!(back.contains(r#""annotations":[{},"#), "{back}");
        assert!(back.contains(r#""scan_uid":"s""#) && back.contains(r#""annotation_uid":"u""#));
    }

    #[test]
    fn rz_90_turns_annotation_into_world() {
        let b = Box3 {
            center: Vector3::new(1.0, 2.0, 3.0),
            sizes: Vector3::new(0.2, 0.4, 0.6),
            rotation: Vector3::zeros(),
        };
        let mp = b.mp_center();
        assert!((mp - Vector3::new(2.0, -1.0, 3.0)).norm() < 1e-12, "{mp}");
        assert_eq!(annotation_to_world(&b.center), Vector3::new(2.0, -1.0, 3.0));
        assert_eq!(world_to_annotation(&annotation_to_world(&b.center)), b.center);
    }
}
