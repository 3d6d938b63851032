//! Every tuned number of chunked mapping in one place, each with what it guards against and
//! the measurement behind it (a `cargo bench --bench chunked` or `long_clip` command and its
//! seed, or a test). The modules that use a value re-export it under their own name, so
//! `leftovers::MAX_ERROR_RATIO` and `heuristics::MAX_ERROR_RATIO` are the same constant. A
//! value no measurement supports says so ("a guess"). docs/heuristics.md tables them.

// ---- continuity.rs ----

/// A frame jumps when it lies further than this many times its neighbours' distance from their
/// midpoint (smooth motion keeps it near 0: the midpoint of a walk's two neighbours is the
/// frame's own place up to the acceleration)…
///
/// A guess: no bench has measured another value.
pub const MAX_JUMP_RATIO: f64 = 2.0;

/// …and further than this fraction of the piece's extent (in a pause the neighbours hardly move,
/// so the ratio alone would flag their noise).
///
/// A guess: no bench has measured another value.
pub const MIN_JUMP_OF_EXTENT: f64 = 0.02;

/// Neighbours count only this many mapped frames away at most (clip frames times the keyframe
/// stride): one missing neighbour is allowed.
///
/// A guess: no bench has measured another value.
pub const MAX_NEIGHBOUR_GAP: usize = 2;

// ---- leftovers.rs ----

/// Rounds of registration and triangulation per model at most (each round reaches the frames
/// that see the points the round before triangulated).
///
/// A guess: no bench has measured another value.
pub const MAX_ROUNDS: usize = 4;

/// Iterations of `point_triangulator`'s points-only adjustment (the mapper's
/// `Mapper.ba_global_max_num_iterations`, 30 in `long`). The final `bundle_adjuster` refines
/// points and poses after this step, so the points need only be near: on the 1,920-frame bench
/// clip's merge (24 models, 737 frames registered) 5 iterations took the leftovers from 73 s
/// to 40 s with the same frames registered and 14.6 mm RMS against 14.4 mm after the final
/// adjustment; 2 iterations, 32 s and 17.2 mm. The cost after 5 was within 0.2% of that after 30.
pub const TRIANGULATOR_BA_ITERATIONS: usize = 5;

/// A frame this step registered whose mean reprojection error is above this many times the
/// median of the model's own frames nearest it ([`LOCAL_REFERENCE_FRAMES`]) is removed again,
/// unless held by two frames that fit ([`super::leftovers::poorly_fitting`]). Judged after the model's final
/// adjustment ([`super::adjust::remove_poor_leftovers`]); with `--no-final-ba`, here, after the
/// rounds.
///
/// Why: at the end of a model, in a head turn the windows could not map, PnP against the
/// model's points can place a run of frames smoothly wrong, so the continuity check (a frame
/// against its neighbours) does not see them. On the 1,920-frame bench database frame 1,650
/// extended a model backwards 413 mm off the truth (the model 10 mm RMS).
///
/// Why after the adjustment: before it, sound frames fit as badly. The 480-frame bench
/// database's frames 440–447, a turn in place between two models, 5–17 mm off the truth, had
/// 2.0–2.6× their neighbours' error after the rounds, frame 309 2.9×, while frame 1,651 (87 mm
/// off) had 2.5×; judged before, 5 of those 480 frames were left in no model (98.96%
/// registered, the single mapper 100%). After the adjustment every sound one was within 1.5×
/// (frames 29 and 31 1.5×, 440 1.3×, the rest ≤ 1.2×) and frame 1,650 stayed at 3.1×
/// (1,651 fell to 1.5× and stays). Removing a frame after the adjustment leaves the rest as
/// adjusted with it: at 1,920 frames 10.3 mm RMS against 9.7 mm when judged before.
pub const MAX_ERROR_RATIO: f64 = 2.0;

/// How many of the model's own frames, the nearest in clip order, a new frame's error is
/// compared with ([`MAX_ERROR_RATIO`]). Why local: a model's error varies along it (with the
/// points each stretch sees). On the 480-frame bench database, after the rounds, frames 29 and
/// 31 (between keyframes, 55 mm off the truth like their neighbours) had 0.78 px against the
/// model's median 0.35 px, 2.2×, and against the ten frames nearest them, 0.45 px, 1.7×.
pub const LOCAL_REFERENCE_FRAMES: usize = 10;

// ---- merge.rs ----

/// The similarity between two pieces counts a shared frame as an inlier when its centre lands
/// within this fraction of the first piece's spread of centres (RMS distance from their
/// centroid; floor 1e-6 model units)…
///
/// A guess: no bench has measured another value.
pub const MERGE_CENTRE_THRESHOLD: f64 = 0.01;

/// …and its rotation within this many degrees.
///
/// A guess: no bench has measured another value.
pub const MERGE_ROTATION_THRESHOLD_DEG: f64 = 3.0;

/// Observations farther than this (pixels) from their merged point are dropped, when the
/// mapper's options do not say (`Mapper.filter_max_reproj_error`). Not tuned: COLMAP's own
/// default for that option, so merged models are filtered as the mapper filters its own.
pub const DEFAULT_MAX_REPROJ_ERROR_PX: f64 = 4.0;

/// The largest scale between two joined pieces, either way. COLMAP's mapper normalises each
/// model to one extent, so two pieces' scales differ by about the ratio of what they cover:
/// 0.35–2.7 on the bench's accepted edges. At 1,920 frames one edge fitted 1.2e-6 (13 of 15
/// shared frames "agreeing" because one piece's shared centres had collapsed to a point) and
/// its merged model was 250 mm RMS off the truth.
pub const MAX_SCALE_RATIO: f64 = 1000.0;

/// Without enough shared points, the shared frames' centres must spread over at least this many
/// inlier thresholds (RMS from their centroid) to fix the scale.
///
/// A guess: no bench has measured another value.
pub const MIN_SPREAD_IN_THRESHOLDS: f64 = 3.0;

// ---- merge_points.rs ----

/// Fewer shared points than this leave the similarity to the shared frames alone.
///
/// A guess: no bench has measured another value.
pub const MIN_SHARED_POINTS: usize = 20;

/// Point triples drawn per edge.
///
/// A guess: no bench has measured another value.
pub const POINT_HYPOTHESES: usize = 300;

/// Observations per piece that judge a shared point (the first of its track).
///
/// A guess: no bench has measured another value.
pub const OBSERVATIONS_PER_POINT: usize = 3;

// ---- remap.rs ----

/// Of the frames two pieces share, at least this share must agree with the edge's similarity
/// for neither to be suspected of a bend. On the bench databases the edges between healthy
/// pieces carried 83–100% of their shared frames; those into bent models 3 of 15 (refused),
/// 9 of 15 and 11 of 20 (accepted: at least half agreed), and 0 of 13.
pub const MIN_AGREEING_SHARE: f64 = 0.75;

/// A piece whose mean reprojection error exceeds the median piece's by this factor is suspected
/// of a bend even where no edge shows it: a bent model is a compromise its observations pull
/// against. Measured on the bench's keyframe pieces (320×240, as the merge reads them; median
/// 0.27 px): at 1,920 frames the healthy ones at most 1.18× the median, the five bent ones
/// (400–1,100 mm off the truth over 36–60 frames, where the healthy were within 40 mm) at
/// 1.32–2.62×, three of them in no edge at all (they had joined no other piece); at 960 frames
/// the healthy at most 1.11×, the bent one at 1.16× (its edge named it).
pub const MAX_RELATIVE_REPROJ_ERROR: f64 = 1.25;

/// A joined edge (at least half its shared frames agreed) carrying fewer than
/// [`MIN_AGREEING_SHARE`] of them names its piece only where that piece's mean reprojection
/// error is also at least this factor of the median piece's. Why: the edge's inlier threshold
/// is a share of the first piece's spread, so two small straight pieces can agree on few
/// frames. On the 1,920-frame database of `--bench chunked` (seed 12) two such edges, 5/1 – 6/1 (6 of 12)
/// and 17/1 – 18/1 (9 of 13), joined pieces 2–8 mm from the truth, and the named pieces were at
/// 0.99× and 1.10× the median (the healthy pieces of that database reach 1.11×); their two
/// every-frame remaps cost 46 s of one core and came out no better (1.5–15.4 mm). The least bent
/// piece measured was at 1.16× (960 frames, named by a refused edge), the others at 1.32–2.26×
/// (1,920 frames, all named by their error alone). Refused edges need no such support.
pub const MIN_JOINED_EDGE_RELATIVE_REPROJ_ERROR: f64 = 1.15;

/// A refused edge (fewer than half its shared frames agreed) names its piece only where that
/// piece's mean reprojection error is at least this factor of the median piece's. Why: two
/// straight pieces can disagree on shared frames that sit at both their ends. On the
/// 1,920-frame database of `--bench chunked` (seed 12) the two sub-models of window 12, 7.7 and 6.5 mm from
/// the truth, shared 7 frames at their ends, of which 2 agreed; their errors were 1.001× and
/// 1.000× the median, and the every-frame remap the higher one named cost 34 s of one core. The
/// bent pieces named by refused edges so far were at 1.16× (960 frames, two databases of that
/// bench: 300 mm from the truth) and 1.73×.
pub const MIN_REFUSED_EDGE_RELATIVE_REPROJ_ERROR: f64 = 1.05;

/// Iterations of each global adjustment in an every-frame run at most (the mapper's
/// `Mapper.ba_global_max_num_iterations`; `long` has 30). Over every frame of a stretch the
/// global adjustments are most of the run (on the 1,920-frame bench clip 70 of window 12's
/// 90 s, 24 adjustments each stopped at the cap), and the merge's final adjustment follows.
/// Measured on the four windows the 1,920-frame bench remaps (one thread each, window 0's
/// camera): 10 iterations took them from 91, 32, 65 and 39 s to 52, 17, 49 and 25 s with the
/// same sub-models and 9.1, 9.2, 11.4 and 8.1 mm RMS against 9.4, 9.2, 10.8 and 8.2 mm; with 5,
/// window 12 came out bent (764 mm). The 960-frame bench's one remap: 35 s to 30 s, 14.5 mm to
/// 14.8 mm.
pub const EVERY_FRAME_BA_ITERATIONS: usize = 10;

/// A run over the other keyframes replaces the keyframe run when it registers at least this
/// share of the frames that one did (of its own frames, as many). Why not all: on the
/// 1,920-frame database of `--bench chunked` (seed 12) window 3's run over the other keyframes registered 53
/// frames in two straight sub-models (7 and 4 mm from the truth) where its keyframe run had 54,
/// one of its pieces 479 mm off; kept only with as many, the window went on to an every-frame
/// run (20 s of one core). A frame it misses can still come in through the leftover step, and a
/// run still bent is judged again after the merge.
pub const MIN_OTHER_KEYFRAMES_REGISTERED_SHARE: f64 = 0.9;

/// Pieces with fewer registered images are not judged by their reprojection error (a few
/// images' mean is noise).
///
/// A guess: no bench has measured another value.
pub const MIN_JUDGED_IMAGES: usize = 10;

// ---- scale.rs ----

/// A frame's median depth differing from the run before it by more than this factor (either
/// way), confirmed by the frames after it, starts a new run.
///
/// A guess: no bench has measured another value.
pub const MAX_DEPTH_RATIO: f64 = 8.0;

/// Frames that the jump must hold for (the frame itself and the next ones with a depth): one
/// frame facing a near wall is not a break.
///
/// A guess: no bench has measured another value.
pub const CONFIRM: usize = 3;

/// A run's depth is the median of its last this many frames' depths.
///
/// A guess: no bench has measured another value.
pub const RECENT: usize = 3;

/// A frame observing fewer 3D points has no depth of its own (it stays in the run it falls in).
///
/// A guess: no bench has measured another value.
pub const MIN_POINTS: usize = 10;

/// Runs of fewer frames are dropped rather than kept as pieces.
///
/// A guess: no bench has measured another value.
pub const MIN_RUN: usize = 3;

// ---- window_map.rs ----

/// A split window is mapped again with its own camera only where its sub-models hold at least
/// this share of the window's frames twice: the same stretch reconstructed again because the
/// first model could not go on, the sign of a camera that does not fit. Measured: on a
/// 240-frame test database a window of 80 split into 24 + 76 frames with 20 in both, both bent
/// by 0.2-0.5 m, and its own intrinsics gave one model of 80 at 13 mm. The splits of keyframe
/// windows at a head turn are clean: on the 960- and 1,920-frame bench databases 23 windows
/// of 60 split, with 0-5 frames in two sub-models, and the retry that every split used to get
/// was kept for none of them (nor for a split of 68 + 20 with 8 twice on another 240-frame
/// database), while it cost 144 s of the 1,920-frame row's 460 s of mapper time.
pub const MIN_TWICE_REGISTERED_SHARE: f64 = 0.15;

// ---- windows.rs ----

/// The largest keyframe stride: a sequential matcher's overlap is 5-10 frames, and keyframes
/// further apart than that share no matches.
///
/// A guess: no bench has measured another value.
pub const MAX_STRIDE: usize = 8;

/// A keyframe's successor must share at least this many verified matches (inliers of the
/// pair's two-view geometry) with it, or the next frame is taken instead: COLMAP's
/// `Mapper.init_min_num_inliers` default, the least it trusts a pair to start a model from.
///
/// A guess: no bench has measured another value.
pub const MIN_KEYFRAME_INLIERS: usize = 100;

/// `Mapper.init_min_tri_angle` in the windows, unless the profile or `--colmap-option` sets
/// one (COLMAP's default is 16°). COLMAP halves its initialisation thresholds only while no model
/// exists, so a window whose first model ends at a quick head turn starts no second one from the
/// frames beyond it at 16°: on the 1,920-frame bench clip the windows of 60 keyframes registered
/// 21–60 of them, each the stretch on one side of the turn it started next to. At 8° the same
/// windows started a second (and third) model on the other side: 21 → 53, 29 → 64 and 27 → 65
/// frames in three windows, centre RMSE 2–7 mm in each, as before. Applies to the windows only:
/// the single mapper keeps the profile's value.
pub const WINDOW_INIT_MIN_TRI_ANGLE_DEG: f64 = 8.0;
