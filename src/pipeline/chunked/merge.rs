//! The native merge of chunked mapping: the sub-models ("pieces") that the windows' mappers
//! wrote, all from one `database.db`, joined into as few models as their shared frames allow.
//!
//! Why this and not `colmap model_merger`: every piece comes from the same database, so an
//! image id and a keypoint index mean the same thing in every piece. Two 3D points that hold
//! the same observation `(image id, keypoint index)` are the same track, and are merged into
//! one point instead of lying side by side as `model_merger`'s duplicated layers do.
//!
//! Steps (pure, unit-tested on synthetic models):
//! 1. Pieces sharing at least `min_shared` registered images are candidate edges. Each edge's
//!    similarity is the candidate (the shared images' fit on centres *and* rotations,
//!    [`ransac_sim3_oriented`]; their plain fit; fits on the shared 3D points) that most shared
//!    frames and points agree with, points judged by reprojection (see `fit_edge`); it is
//!    accepted with enough agreeing frames, and refused where the frames cannot fix the scale
//!    and too few points are shared.
//! 2. Each connected set of pieces is one model: a maximum spanning tree (by inliers) from its
//!    largest piece carries every piece into the root's frame.
//! 3. A frame registered in several pieces keeps the pose of the piece in which it observes the
//!    most 3D points (the best-constrained one; the windows' edges, where a frame sees the
//!    least of its window, lose).
//! 4. Points: union-find over shared observations. A merged track keeps the observations that
//!    reproject within `max_reproj_error` (pixels) from the best member position; others are
//!    dropped ("split" tracks), and a track left with fewer than two observations is dropped.
//!    An image observes a merged point at most once.

use std::collections::{BTreeMap, BTreeSet, HashMap};

use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::colmap::model::{INVALID_POINT3D_ID, Point3D, Reconstruction, TrackElement};
use crate::geometry::Sim3;
use crate::geometry::ransac::{RansacOptions, ransac_sim3_oriented};

pub use super::heuristics::MAX_SCALE_RATIO;
use super::heuristics::MIN_SHARED_POINTS;
use super::heuristics::MIN_SPREAD_IN_THRESHOLDS;
use super::merge_points::{agreeing_points, best_by_points, centroid_of, shared_points};

/// One sub-model of one window.
#[derive(Clone, Debug)]
pub struct Piece {
    /// Window index.
    pub window: usize,
    /// Sub-model folder name in the window's output (`0`, `1`, …).
    pub sub: String,
    pub model: Reconstruction,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MergeOptions {
    /// Pieces are joined only where they share at least this many registered images.
    pub min_shared: usize,
    /// Inlier threshold of the similarity, as a fraction of the spread of the first piece's
    /// centres (RMS distance from their centroid), with a floor of 1e-6 model units.
    pub centre_threshold: f64,
    /// Rotation threshold of the similarity, degrees.
    pub rotation_threshold_deg: f64,
    /// Observations farther than this (pixels) from their merged point are dropped.
    pub max_reproj_error: f64,
}

impl Default for MergeOptions {
    fn default() -> Self {
        use super::heuristics as h;
        Self {
            min_shared: super::ChunkOptions::default().min_shared,
            centre_threshold: h::MERGE_CENTRE_THRESHOLD,
            rotation_threshold_deg: h::MERGE_ROTATION_THRESHOLD_DEG,
            max_reproj_error: h::DEFAULT_MAX_REPROJ_ERROR_PX,
        }
    }
}

/// A candidate edge of the merge graph.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EdgeReport {
    /// `window/sub` of both pieces.
    pub a: String,
    pub b: String,
    pub shared_frames: usize,
    pub inliers: usize,
    pub accepted: bool,
    /// Centre residual RMS of the inliers after the similarity, as a fraction of the spread
    /// of `a`'s centres.
    pub centre_rms_rel: Option<f64>,
    /// Median rotation residual of the inliers, degrees.
    pub rotation_median_deg: Option<f64>,
    /// Scale of `a_from_b`.
    pub scale: Option<f64>,
    /// Why an edge was refused.
    pub reason: Option<String>,
}

/// One merged model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MergedReport {
    /// `window/sub` of its pieces, the root (largest) first.
    pub pieces: Vec<String>,
    pub images: usize,
    pub points: usize,
}

/// What the merge did, for `report.json`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MergeReport {
    pub pieces: usize,
    pub edges: Vec<EdgeReport>,
    pub models: Vec<MergedReport>,
    /// Tracks made of points of more than one piece and kept whole.
    pub tracks_merged: usize,
    /// Tracks that lost observations (disagreeing members or the frame's pose from another
    /// piece) but kept at least two.
    pub tracks_split: usize,
    /// Tracks left with fewer than two consistent observations, removed.
    pub tracks_dropped: usize,
    pub observations_dropped: usize,
    /// Frames registered in more than one piece (each keeps one pose, see the module doc).
    pub frames_shared: usize,
    pub pose_rule: String,
    pub seconds: f64,
}

/// Joins `pieces` into models, largest first.
pub fn merge_pieces(pieces: &[Piece], opts: &MergeOptions) -> (Vec<Reconstruction>, MergeReport) {
    let t0 = std::time::Instant::now();
    let mut report = MergeReport {
        pieces: pieces.len(),
        pose_rule: "a frame in several pieces keeps the pose of the piece where it observes the most 3D points".into(),
        ..Default::default()
    };
    let label = |i: usize| format!("{}/{}", pieces[i].window, pieces[i].sub);

    // 1. Edges.
    let mut accepted: Vec<(usize, usize, usize, Sim3)> = Vec::new(); // (a, b, inliers, a_from_b)
    for a in 0..pieces.len() {
        for b in a + 1..pieces.len() {
            let shared: Vec<u32> =
                pieces[a].model.images.keys().filter(|id| pieces[b].model.images.contains_key(id)).copied().collect();
            if shared.is_empty() {
                continue;
            }
            let mut e = EdgeReport {
                a: label(a),
                b: label(b),
                shared_frames: shared.len(),
                inliers: 0,
                accepted: false,
                centre_rms_rel: None,
                rotation_median_deg: None,
                scale: None,
                reason: None,
            };
            if shared.len() < opts.min_shared {
                e.reason = Some(format!("{} shared frames, fewer than {}", shared.len(), opts.min_shared));
            } else {
                match fit_edge(&pieces[a].model, &pieces[b].model, &shared, opts) {
                    Ok((sim, inliers, rms, rot)) => {
                        e.inliers = inliers;
                        e.centre_rms_rel = Some(rms);
                        e.rotation_median_deg = Some(rot);
                        e.scale = Some(sim.scale);
                        if !(1.0 / MAX_SCALE_RATIO..=MAX_SCALE_RATIO).contains(&sim.scale) {
                            e.reason = Some(format!(
                                "the similarity's scale {:.3e} is beyond {MAX_SCALE_RATIO:.0}× either way: one piece has collapsed",
                                sim.scale
                            ));
                        } else if inliers >= opts.min_shared && 2 * inliers >= shared.len() {
                            e.accepted = true;
                            accepted.push((a, b, inliers, sim));
                        } else {
                            e.reason = Some(format!(
                                "{inliers} of {} shared frames agree with one similarity (need {} and half)",
                                shared.len(),
                                opts.min_shared
                            ));
                        }
                    }
                    Err(reason) => e.reason = Some(reason),
                }
            }
            report.edges.push(e);
        }
    }

    // 2. Spanning trees (Prim by inliers) from each component's largest piece.
    let size = |i: usize| pieces[i].model.images.len();
    let mut to_root: Vec<Option<(usize, Sim3)>> = vec![None; pieces.len()];
    let mut components: Vec<Vec<usize>> = Vec::new();
    let mut order: Vec<usize> = (0..pieces.len()).collect();
    order.sort_by_key(|&i| (std::cmp::Reverse(size(i)), i));
    for &root in &order {
        if to_root[root].is_some() {
            continue;
        }
        to_root[root] = Some((root, Sim3::identity()));
        let mut comp = vec![root];
        loop {
            // The strongest edge from the tree to a piece outside it.
            let mut best: Option<(usize, usize, Sim3)> = None; // (inliers, new piece, root_from_new)
            for (a, b, n, a_from_b) in &accepted {
                let (inside, outside, inside_from_outside) = match (to_root[*a].is_some(), to_root[*b].is_some()) {
                    (true, false) => (*a, *b, *a_from_b),
                    (false, true) => (*b, *a, a_from_b.inverse()),
                    _ => continue,
                };
                let Some((r, root_from_inside)) = to_root[inside] else { continue };
                if r != root {
                    continue;
                }
                if best.as_ref().is_none_or(|(bn, _, _)| *n > *bn) {
                    best = Some((*n, outside, root_from_inside.compose(&inside_from_outside)));
                }
            }
            let Some((_, p, sim)) = best else { break };
            to_root[p] = Some((root, sim));
            comp.push(p);
        }
        components.push(comp);
    }

    // A frame in pieces of different models goes to one of them only (COLMAP's sub-models
    // never share a frame): the model holding the piece where it observes the most points.
    let mut home: BTreeMap<u32, (usize, usize)> = BTreeMap::new(); // image → (observations, component)
    for (c, comp) in components.iter().enumerate() {
        for &p in comp {
            for (id, im) in &pieces[p].model.images {
                let n = im.points2d.iter().filter(|q| q.has_point3d()).count();
                if home.get(id).is_none_or(|(m, _)| n > *m) {
                    home.insert(*id, (n, c));
                }
            }
        }
    }

    // 3–4. One model per component.
    let mut models = Vec::new();
    for (c, comp) in components.iter().enumerate() {
        let belongs = |id: u32| home.get(&id).is_some_and(|(_, h)| *h == c);
        let (model, stats) = build_model(pieces, comp, &to_root, opts, &belongs);
        report.tracks_merged += stats.merged;
        report.tracks_split += stats.split;
        report.tracks_dropped += stats.dropped;
        report.observations_dropped += stats.observations_dropped;
        report.frames_shared += stats.frames_shared;
        report.models.push(MergedReport {
            pieces: comp.iter().map(|&i| label(i)).collect(),
            images: model.images.len(),
            points: model.points3d.len(),
        });
        models.push(model);
    }
    // A piece whose every frame went to another model leaves nothing.
    let mut idx: Vec<usize> = (0..models.len()).filter(|&i| !models[i].images.is_empty()).collect();
    idx.sort_by_key(|&i| (std::cmp::Reverse(models[i].images.len()), i));
    let models: Vec<Reconstruction> = idx.iter().map(|&i| models[i].clone()).collect();
    report.models = idx.iter().map(|&i| report.models[i].clone()).collect();
    report.seconds = t0.elapsed().as_secs_f64();
    (models, report)
}

/// `a_from_b` from the shared frames: (similarity, inliers, centre RMS / spread, median
/// rotation residual in degrees).
fn fit_edge(
    a: &Reconstruction,
    b: &Reconstruction,
    shared: &[u32],
    opts: &MergeOptions,
) -> Result<(Sim3, usize, f64, f64), String> {
    let src: Vec<Vector3<f64>> = shared.iter().map(|id| b.images[id].cam_from_world.center()).collect();
    let dst: Vec<Vector3<f64>> = shared.iter().map(|id| a.images[id].cam_from_world.center()).collect();
    // For each frame, the rotation part of a_from_b it implies: R = R_a⁻¹ · R_b.
    let rots: Vec<UnitQuaternion<f64>> = shared
        .iter()
        .map(|id| a.images[id].cam_from_world.rotation.inverse() * b.images[id].cam_from_world.rotation)
        .collect();
    // The scale of the threshold: the spread of all of `a`'s centres. The shared frames' own
    // spread would do when the camera walks, but a head turning in place puts them within
    // centimetres of each other, and a threshold relative to that refuses good joins.
    let all: Vec<Vector3<f64>> = a.images.values().map(|im| im.cam_from_world.center()).collect();
    let centroid = all.iter().sum::<Vector3<f64>>() / all.len() as f64;
    let spread = (all.iter().map(|d| (d - centroid).norm_squared()).sum::<f64>() / all.len() as f64).sqrt();
    if !(spread.is_finite() && spread > 0.0) {
        return Err("the piece's centres coincide".into());
    }
    let ro = RansacOptions { max_error: (opts.centre_threshold * spread).max(1e-6), seed: 15, ..Default::default() };
    let max_rot = opts.rotation_threshold_deg.to_radians();
    // Hypotheses: the similarity of the shared frames (centres and rotations), and the
    // similarities of minimal sets of the 3D points both pieces triangulated (the same
    // observation in both). Each is scored by how many of those points it carries onto each
    // other within the reprojection error, in both pieces' images: the points spread through
    // the scene, so they pin the scale even when the shared frames' centres lie close together
    // (a head turning in place), where the frames alone got the scale wrong by enough to bend a
    // merged model by metres; and a reprojection error, unlike a distance, does not let far,
    // poorly triangulated points outvote near ones (a Euclidean fit on the points once missed
    // the frames' scale by 13%). The shared frames then check the winner.
    let frames_fit = ransac_sim3_oriented(&src, &dst, &rots, &ro, max_rot).map(|r| r.model);
    let frame_inliers = |m: &Sim3| -> Vec<bool> {
        (0..shared.len())
            .map(|i| {
                (m.transform_point(&src[i]) - dst[i]).norm() <= ro.max_error && m.rotation.angle_to(&rots[i]) <= max_rot
            })
            .collect()
    };
    let count = |v: &[bool]| v.iter().filter(|&&x| x).count();
    let points = shared_points(a, b);
    let use_points = points.len() >= MIN_SHARED_POINTS;
    let px = opts.max_reproj_error;
    // Candidates: the frames' robust fit, their plain least-squares fit (where the shared
    // centres lie close together, the robust fit can pick a scale that lets most of them agree
    // by shrinking), and the best fit on the points. Each is scored by the share of frames and
    // the share of points that agree with it: a frames-only fit with the wrong scale carries no
    // point, and a fit on a few points near one window's end carries no frame.
    let mut candidates: Vec<Sim3> = frames_fit.into_iter().collect();
    candidates.extend(crate::geometry::umeyama(&src, &dst, true));
    if use_points && let Some((m, _)) = best_by_points(a, b, &points, frames_fit, px) {
        // The points' scale and rotation with the frames' translation: where the shared
        // points lie far from the cameras, they carry a similarity whose translation is
        // centimetres off (reprojection barely sees it), and the frames then disagree.
        let (cs, cd) = (centroid_of(&src), centroid_of(&dst));
        candidates.push(Sim3 { translation: cd - m.scale * (m.rotation * cs), ..m });
        // The points' scale with the shared frames' own rotation (their Karcher mean) and
        // translation. Where the shared frames lie close together (a pause) their centres
        // cannot fix the scale, and the points' rotation can be degrees off when the points
        // lie on one side of the view; each frame's own rotation is good to a fraction of a
        // degree. Seen on the 240-frame test clip: 8 frames within 4 cm of each other, the
        // frames' fit at scale 1.10 (the truth's 1.25) carried under half of the points, the
        // points' fits (1.25) one frame's rotation of 8, so the edge was refused.
        if let Some(r) = crate::geometry::rotavg::karcher_mean(&rots, 1e-12, 50) {
            let rotation = r.rotation;
            candidates.push(Sim3 { scale: m.scale, rotation, translation: cd - m.scale * (rotation * cs) });
        }
        candidates.push(m);
    }
    // A candidate must carry at least half of the shared points, when there are enough of
    // them to judge: on the test clip, the frames' fits that shrank the scale carried none.
    // Each is counted once; the counts are logged (debug) and scored.
    let mut best: Option<(f64, Sim3)> = None;
    for m in &candidates {
        let frames = count(&frame_inliers(m));
        let agreeing = if use_points { agreeing_points(a, b, m, &points, px).len() } else { 0 };
        tracing::debug!(
            "merge: candidate scale {:.4}: {frames} of {} frames, {agreeing} of {} points agree",
            m.scale,
            shared.len(),
            points.len()
        );
        let f = frames as f64 / shared.len() as f64;
        let sc = if use_points {
            let p = agreeing as f64 / points.len() as f64;
            if p < 0.5 {
                continue;
            }
            f + p
        } else {
            f
        };
        if best.is_none_or(|(b, _)| sc > b) {
            best = Some((sc, *m));
        }
    }
    let model = best.map(|(_, m)| m);
    if use_points && model.is_none() {
        return Err(format!("no similarity carries half of the {} shared 3D points within {px} px", points.len()));
    }
    // Without enough shared points the frames alone must fix the scale, and they cannot when
    // they lie within a few thresholds of each other (a head turning in place): any scale
    // keeps them together. Seen at 960 frames: 6 shared frames within 11 mm and 1 shared
    // point gave a scale of 0.33 that bent the merged model by 0.75 m, and two sub-models of
    // one window sharing 8 such frames (and no point) a scale of 0.
    let own = centroid_of(&dst);
    let shared_spread = (dst.iter().map(|d| (d - own).norm_squared()).sum::<f64>() / dst.len() as f64).sqrt();
    if !use_points && shared_spread < MIN_SPREAD_IN_THRESHOLDS * ro.max_error {
        return Err(format!(
            "the {} shared frames lie within {:.3} of each other ({:.1}% of the piece's spread), too close to fix the scale, and share {} 3D points (need {MIN_SHARED_POINTS})",
            shared.len(),
            shared_spread,
            100.0 * shared_spread / spread,
            points.len()
        ));
    }
    let model = model.ok_or_else(|| "no similarity fits the shared frames".to_string())?;
    let inliers = frame_inliers(&model);
    let r = crate::geometry::ransac::RansacResult {
        model,
        num_inliers: inliers.iter().filter(|&&x| x).count(),
        inliers,
        iterations: 0,
    };
    let inl: Vec<usize> = (0..shared.len()).filter(|&i| r.inliers[i]).collect();
    if inl.is_empty() {
        return Err(NO_FRAME_AGREES.into());
    }
    let rms = (inl.iter().map(|&i| (r.model.transform_point(&src[i]) - dst[i]).norm_squared()).sum::<f64>()
        / inl.len() as f64)
        .sqrt()
        / spread;
    let mut rot: Vec<f64> = inl.iter().map(|&i| r.model.rotation.angle_to(&rots[i]).to_degrees()).collect();
    let rot_med = crate::geometry::robust::median_in_place(&mut rot).unwrap_or(f64::NAN);
    Ok((r.model, r.num_inliers, rms, rot_med))
}

/// The reason of an edge whose best similarity carried none of the shared frames: a fit, so a
/// disagreement of the two pieces (the remap counts it), unlike too few or too close frames.
pub const NO_FRAME_AGREES: &str = "no shared frame agrees with a similarity";

/// A merged track's candidate position: (observations within the error, their error sum, those
/// observations with their errors, colour, position).
type Candidate = (usize, f64, Vec<(TrackElement, f64)>, [u8; 3], Vector3<f64>);

#[derive(Default)]
struct BuildStats {
    merged: usize,
    split: usize,
    dropped: usize,
    observations_dropped: usize,
    frames_shared: usize,
}

/// Union-find with path halving.
struct Dsu(Vec<usize>);

impl Dsu {
    fn find(&mut self, mut x: usize) -> usize {
        while self.0[x] != x {
            self.0[x] = self.0[self.0[x]];
            x = self.0[x];
        }
        x
    }
    fn union(&mut self, a: usize, b: usize) {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra != rb {
            self.0[ra.max(rb)] = ra.min(rb);
        }
    }
}

/// Cameras of a merged model: the root piece's (`comp[0]`), then any camera only another
/// piece has.
fn merged_cameras(pieces: &[Piece], comp: &[usize]) -> BTreeMap<u32, crate::colmap::model::Camera> {
    let mut cameras = pieces[comp[0]].model.cameras.clone();
    for &p in comp {
        for (id, c) in &pieces[p].model.cameras {
            cameras.entry(*id).or_insert_with(|| c.clone());
        }
    }
    cameras
}

fn build_model(
    pieces: &[Piece],
    comp: &[usize],
    to_root: &[Option<(usize, Sim3)>],
    opts: &MergeOptions,
    belongs: &dyn Fn(u32) -> bool,
) -> (Reconstruction, BuildStats) {
    let mut stats = BuildStats::default();
    let root = comp[0];
    let sim = |p: usize| to_root[p].map(|(_, s)| s).unwrap_or_else(Sim3::identity);

    let cameras = merged_cameras(pieces, comp);

    // Poses: for each image, the piece where it observes the most 3D points.
    let mut chosen: BTreeMap<u32, usize> = BTreeMap::new();
    let mut seen_in: BTreeMap<u32, usize> = BTreeMap::new();
    for &p in comp {
        for (id, im) in pieces[p].model.images.iter().filter(|(id, _)| belongs(**id)) {
            *seen_in.entry(*id).or_default() += 1;
            let n = im.points2d.iter().filter(|q| q.has_point3d()).count();
            let better = match chosen.get(id) {
                None => true,
                Some(&q) => {
                    let m = pieces[q].model.images[id].points2d.iter().filter(|x| x.has_point3d()).count();
                    n > m
                }
            };
            if better {
                chosen.insert(*id, p);
            }
        }
    }
    stats.frames_shared = seen_in.values().filter(|&&n| n > 1).count();
    let mut images: BTreeMap<u32, crate::colmap::model::Image> = BTreeMap::new();
    for (&id, &p) in &chosen {
        let mut im = pieces[p].model.images[&id].clone();
        im.cam_from_world = sim(p).transform_cam_from(&im.cam_from_world);
        for q in im.points2d.iter_mut() {
            q.point3d_id = INVALID_POINT3D_ID;
        }
        images.insert(id, im);
    }

    // Points: every (piece, point) is a node; shared observations join nodes.
    let mut nodes: Vec<(usize, u64)> = Vec::new();
    for &p in comp {
        nodes.extend(pieces[p].model.points3d.keys().map(|&id| (p, id)));
    }
    let mut dsu = Dsu((0..nodes.len()).collect());
    let mut owner: HashMap<(u32, u32), usize> = HashMap::new();
    for (n, &(p, id)) in nodes.iter().enumerate() {
        for t in &pieces[p].model.points3d[&id].track {
            match owner.get(&(t.image_id, t.point2d_idx)) {
                Some(&m) => dsu.union(n, m),
                None => {
                    owner.insert((t.image_id, t.point2d_idx), n);
                }
            }
        }
    }
    let mut clusters: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
    for n in 0..nodes.len() {
        clusters.entry(dsu.find(n)).or_default().push(n);
    }

    let reproj = |xyz: &Vector3<f64>, t: &TrackElement| -> Option<f64> {
        let im = images.get(&t.image_id)?;
        let cam = cameras.get(&im.camera_id)?;
        let obs = im.points2d.get(t.point2d_idx as usize)?;
        let uv = cam.project(&im.cam_from_world.transform_point(xyz))?;
        Some((uv - obs.xy).norm())
    };
    let mut points: BTreeMap<u64, Point3D> = BTreeMap::new();
    for members in clusters.values() {
        let mut track: BTreeSet<(u32, u32)> = BTreeSet::new();
        let mut candidates: Vec<(Vector3<f64>, [u8; 3])> = Vec::new();
        for &n in members {
            let (p, id) = nodes[n];
            let pt = &pieces[p].model.points3d[&id];
            track.extend(pt.track.iter().map(|t| (t.image_id, t.point2d_idx)));
            candidates.push((sim(p).transform_point(&pt.xyz), pt.rgb));
        }
        // The member position that most observations agree with (then the lowest error).
        let mut best: Option<Candidate> = None;
        for (xyz, rgb) in &candidates {
            let mut ok = Vec::new();
            let mut sum = 0.0;
            for &(image_id, point2d_idx) in &track {
                let t = TrackElement { image_id, point2d_idx };
                if let Some(e) = reproj(xyz, &t).filter(|e| *e <= opts.max_reproj_error) {
                    ok.push((t, e));
                    sum += e;
                }
            }
            let better = match &best {
                None => true,
                Some((n, s, ..)) => ok.len() > *n || (ok.len() == *n && sum < *s),
            };
            if better {
                best = Some((ok.len(), sum, ok, *rgb, *xyz));
            }
        }
        let Some((_, _, ok, rgb, xyz)) = best else { continue };
        // An image observes a point once: keep its observation with the lowest error.
        let mut per_image: BTreeMap<u32, (TrackElement, f64)> = BTreeMap::new();
        for (t, e) in ok {
            let keep = per_image.get(&t.image_id).is_none_or(|(_, e0)| e < *e0);
            if keep {
                per_image.insert(t.image_id, (t, e));
            }
        }
        let kept = per_image.len();
        stats.observations_dropped += track.len() - kept;
        if kept < 2 {
            stats.dropped += 1;
            continue;
        }
        if kept < track.len() {
            stats.split += 1;
        } else if members.len() > 1 {
            stats.merged += 1;
        }
        let id = points.len() as u64 + 1;
        let error = per_image.values().map(|(_, e)| e).sum::<f64>() / kept as f64;
        let track: Vec<TrackElement> = per_image.values().map(|(t, _)| *t).collect();
        points.insert(id, Point3D { id, xyz, rgb, error, track });
    }
    for p in points.values() {
        for t in &p.track {
            if let Some(q) = images.get_mut(&t.image_id).and_then(|im| im.points2d.get_mut(t.point2d_idx as usize)) {
                q.point3d_id = p.id;
            }
        }
    }
    let model =
        Reconstruction { cameras, images, points3d: points, layout: pieces[root].model.layout, ..Default::default() };
    // Frames and rigs (COLMAP ≥ 3.12 pieces) are rebuilt from the merged images.
    let layout = model.layout;
    let model = if layout == crate::colmap::model::ModelLayout::Colmap312 {
        Reconstruction { layout: crate::colmap::model::ModelLayout::Colmap38, ..model }.to_layout(layout)
    } else {
        model
    };
    (model, stats)
}

/// How far (pixels) `xyz` projects from the observation `t` in `model`; `None` when the image,
/// camera or keypoint is missing or the point is behind the camera.
pub fn observation_error(model: &Reconstruction, xyz: &Vector3<f64>, t: &TrackElement) -> Option<f64> {
    let im = model.images.get(&t.image_id)?;
    let cam = model.cameras.get(&im.camera_id)?;
    let xy = im.points2d.get(t.point2d_idx as usize)?.xy;
    Some((cam.project(&im.cam_from_world.transform_point(xyz))? - xy).norm())
}

/// Clears the `point3d_id` of each keypoint in `track` (observations taken out of a point's
/// track, or the rest of a point removed): a keypoint must not name a point that no longer
/// lists it.
pub fn unlink_keypoints(model: &mut Reconstruction, track: &[TrackElement]) {
    for t in track {
        if let Some(q) = model.images.get_mut(&t.image_id).and_then(|im| im.points2d.get_mut(t.point2d_idx as usize)) {
            q.point3d_id = INVALID_POINT3D_ID;
        }
    }
}

/// Drops every observation that reprojects farther than `max_error` pixels (or behind its
/// camera), and points left with fewer than two: the final check after bundle adjustment.
/// Returns (observations dropped, points dropped).
pub fn filter_observations(model: &mut Reconstruction, max_error: f64) -> (usize, usize) {
    let (mut obs, mut pts) = (0, 0);
    let ids: Vec<u64> = model.points3d.keys().copied().collect();
    for id in ids {
        let p = &model.points3d[&id];
        let mut keep = Vec::new();
        let mut sum = 0.0;
        for t in &p.track {
            let e = observation_error(model, &p.xyz, t);
            match e {
                Some(e) if e <= max_error => {
                    keep.push(*t);
                    sum += e;
                }
                _ => obs += 1,
            }
        }
        let removed: Vec<TrackElement> = p.track.iter().filter(|t| !keep.contains(t)).copied().collect();
        unlink_keypoints(model, &removed);
        if keep.len() < 2 {
            unlink_keypoints(model, &keep);
            obs += keep.len();
            model.points3d.remove(&id);
            pts += 1;
        } else if !removed.is_empty() {
            let p = model.points3d.get_mut(&id).expect("present");
            p.error = sum / keep.len() as f64;
            p.track = keep;
        }
    }
    (obs, pts)
}

/// The largest reprojection error of any observation (pixels; `None` when a point cannot be
/// projected into one of its images) and whether some keypoint belongs to two points: the
/// checks the tests and the report make on a merged model.
pub fn max_reprojection_error(model: &Reconstruction) -> Option<f64> {
    let mut worst: f64 = 0.0;
    for p in model.points3d.values() {
        for t in &p.track {
            worst = worst.max(observation_error(model, &p.xyz, t)?);
        }
    }
    Some(worst)
}

/// Keypoints that two 3D points claim (0 for a consistent model).
pub fn keypoints_in_two_tracks(model: &Reconstruction) -> usize {
    let mut seen: HashMap<(u32, u32), u64> = HashMap::new();
    let mut clashes = 0;
    for p in model.points3d.values() {
        for t in &p.track {
            if seen.insert((t.image_id, t.point2d_idx), p.id).is_some_and(|q| q != p.id) {
                clashes += 1;
            }
        }
    }
    clashes
}

#[cfg(test)]
#[path = "merge_tests.rs"]
pub(crate) mod tests;
