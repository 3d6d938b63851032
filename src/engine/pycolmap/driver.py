# vq3d-colmap's pycolmap driver: runs one reconstruction stage through COLMAP 4.x's Python
# package. Kept beside src/engine/pycolmap/mod.rs and embedded in the binary with include_str!;
# `reconstruct --engine pycolmap` writes it to WS/logs/ and runs it once per stage, as a child
# process of the same orchestrator as the COLMAP CLI (own process group, log, cancellation).
#
#   python driver.py --stage probe
#       prints {"pycolmap": VERSION, "groups": {group: {dotted.leaf: {"kind", "default",
#       "members"}}}}: every option the stages below can set, from pycolmap's own todict().
#   python driver.py --stage features|matching|mapping --database_path DB [--image_path DIR]
#       [--image_list_path FILE] [--output_path DIR] [--matcher sequential|exhaustive]
#       [--mapper incremental|global] [--camera_mode auto|single|per_folder|per_image]
#       [--sequential_pairs 3.8|native] [--GROUP.leaf.path VALUE ...]
#   python driver.py --stage import_pairs --database_path DB --match_list_path FILE
#       [--matching.* --verification.* ...]
#       COLMAP's `matches_importer --match_type pairs` (pycolmap's `match_image_pairs`): the
#       pairs FILE lists (`name1 name2` per line) matched and verified; pairs already in DB are
#       skipped. The loop-closure stage.
#   python driver.py --stage bundle_adjust --input_path MODEL --output_path DIR [--mapping.* ...]
#       one global bundle adjustment of MODEL with the incremental mapper's global schedule
#       (what `mapping.*` sets: intrinsics refined, iterations, tolerances, threads), written to
#       DIR: chunked mapping's final adjustment of a merged model.
#   python driver.py --stage register --database_path DB --input_path MODEL --output_path DIR
#       [--mapping.* ...]
#       COLMAP's `image_registrator`: every image of DB that MODEL does not hold is registered
#       into it by PnP against its points (no triangulation, no adjustment: no pose of MODEL
#       moves), the result written to DIR.
#   python driver.py --stage triangulate --database_path DB --image_path DIR --input_path MODEL
#       --output_path OUT [--mapping.* ...]
#       COLMAP's `point_triangulator` with its defaults (existing points kept, poses and
#       intrinsics held): new points from DB's matches between MODEL's posed images.
#
# `--image_list_path` in the mapping stage maps only the frames it lists (pycolmap's
# `image_names`): a chunked window.
#
# `--sequential_pairs 3.8`: with quadratic overlap N, COLMAP 3.8-3.10 pair each image with the
# next N-1 and with the 2^k-th (k < N); COLMAP >= 3.11 (commit 1b55b9a, #2711) with the 2^k-th
# only. A second, linear pass over the next N-1 images adds 3.8's pairs (pairs already in the
# database are not matched again), so a profile written for 3.8 matches the same pairs here.
#
# Options arrive already translated from COLMAP's CLI names and checked against the probe by
# the Rust side; here each value is converted to the type of the option's default, so that a
# value pycolmap would reject fails with the option's name. COLMAP's own log (glog, stderr) is
# moved to stdout so that its progress lines (`Processed file [i/N]`, `Processing image [i/N]`,
# `Registering image #k (num_reg_frames=n)`) reach the progress parser.
import json
import os
import sys

sys.stdout.reconfigure(line_buffering=True)

PLAIN = {"stage", "database_path", "image_path", "image_list_path", "output_path", "matcher", "mapper",
         "camera_mode", "sequential_pairs", "input_path", "match_list_path"}


def fail(msg):
    print(f"vq3d-pycolmap: error: {msg}", flush=True)
    sys.exit(2)


def parse_args(argv):
    plain, opts = {}, []
    i = 0
    while i < len(argv):
        a = argv[i]
        if not a.startswith("--") or i + 1 >= len(argv):
            fail(f"expected `--name value` pairs, got {a!r}")
        name, value = a[2:], argv[i + 1]
        if name in PLAIN:
            plain[name] = value
        else:
            opts.append((name, value))
        i += 2
    return plain, opts


def option_objects(pycolmap, matcher, mapper):
    """The option objects of every group, as the stages pass them to pycolmap."""
    pairing = pycolmap.SequentialPairingOptions() if matcher == "sequential" else pycolmap.ExhaustivePairingOptions()
    mapping = pycolmap.IncrementalPipelineOptions() if mapper == "incremental" else pycolmap.GlobalPipelineOptions()
    return {
        "reader": pycolmap.ImageReaderOptions(),
        "extraction": pycolmap.FeatureExtractionOptions(),
        "matching": pycolmap.FeatureMatchingOptions(),
        "verification": pycolmap.TwoViewGeometryOptions(),
        "pairing": pairing,
        "mapping": mapping,
    }


def kind_of(v):
    if isinstance(v, bool):
        return "bool", None
    if isinstance(v, int):
        return "int", None
    if isinstance(v, float):
        return "float", None
    if isinstance(v, str):
        return "str", None
    members = getattr(type(v), "__members__", None)
    if members:
        return "enum", sorted(members)
    return "other", None


def leaves(obj, prefix, out):
    for key in sorted(obj.todict()):
        v = getattr(obj, key)
        name = f"{prefix}.{key}" if prefix else key
        if hasattr(v, "todict") and not hasattr(type(v), "__members__"):
            leaves(v, name, out)
        else:
            kind, members = kind_of(v)
            out[name] = {"kind": kind, "default": str(v), "members": members}


def probe(pycolmap):
    groups = {}
    for matcher, mapper in (("sequential", "incremental"), ("exhaustive", "global")):
        for g, obj in option_objects(pycolmap, matcher, mapper).items():
            key = g
            if g == "pairing":
                key = f"pairing_{matcher}"
            elif g == "mapping":
                key = f"mapping_{mapper}"
            if key in groups:
                continue
            out = {}
            leaves(obj, "", out)
            groups[key] = out
    print(json.dumps({"pycolmap": pycolmap.__version__, "groups": groups}, sort_keys=True))


def convert(name, current, text):
    if isinstance(current, bool):
        low = text.strip().lower()
        if low in ("1", "true"):
            return True
        if low in ("0", "false"):
            return False
        fail(f"option --{name}: {text!r} is not a boolean (0/1/true/false)")
    try:
        if isinstance(current, int):
            return int(text)
        if isinstance(current, float):
            return float(text)
    except ValueError:
        fail(f"option --{name}: {text!r} is not a {type(current).__name__}")
    if isinstance(current, str):
        return text
    members = getattr(type(current), "__members__", None)
    if members:
        short = text.split(".")[-1]
        if short in members:
            return members[short]
        fail(f"option --{name}: {text!r} is none of {', '.join(sorted(members))}")
    fail(f"option --{name}: cannot be set from the command line (type {type(current).__name__})")


def apply(objs, name, text):
    group, _, path = name.partition(".")
    if group not in objs or not path:
        fail(f"option --{name}: unknown group `{group}` (groups: {', '.join(objs)})")
    target = objs[group]
    parts = path.split(".")
    for p in parts[:-1]:
        if not hasattr(target, p):
            fail(f"option --{name}: `{p}` is not in pycolmap's {type(target).__name__}")
        target = getattr(target, p)
    leaf = parts[-1]
    if not hasattr(target, leaf):
        fail(f"option --{name}: `{leaf}` is not in pycolmap's {type(target).__name__}")
    setattr(target, leaf, convert(name, getattr(target, leaf), text))


def settle_database(db):
    """COLMAP 4 opens its database in WAL mode; fold the log back into the file and return it
    to a rollback journal, so that the database is one file again (the orchestrator moves
    `database.db` from staging into place, and copies it, without its `-wal`/`-shm`)."""
    import sqlite3

    con = sqlite3.connect(db)
    try:
        con.execute("PRAGMA wal_checkpoint(TRUNCATE)")
        mode = con.execute("PRAGMA journal_mode=DELETE").fetchone()[0]
    finally:
        con.close()
    if mode.lower() != "delete":
        fail(f"{db}: could not leave WAL mode (journal_mode is {mode})")


def read_list(path):
    with open(path, encoding="utf-8") as f:
        return [line.strip() for line in f if line.strip()]


def bundle_adjust(pycolmap, plain, mapping):
    """The final adjustment of a merged chunked model (see the header)."""
    src, out = need(plain, "input_path"), need(plain, "output_path")
    rec = pycolmap.Reconstruction(src)
    ba = mapping.get_global_bundle_adjustment()
    ba.ceres.solver_options.num_threads = mapping.num_threads
    before = rec.compute_mean_reprojection_error()
    pycolmap.bundle_adjustment(rec, ba)
    print(f"vq3d-pycolmap: bundle adjustment of {rec.num_reg_images()} images, {rec.num_points3D()} points: "
          f"mean reprojection error {before:.4f} -> {rec.compute_mean_reprojection_error():.4f} px", flush=True)
    os.makedirs(out, exist_ok=True)
    rec.write(out)


def register_images(pycolmap, plain, mapping):
    """COLMAP's `image_registrator` (see the header): the mapper begun on the input model, each
    image it does not pose registered once, in id order, as the CLI does."""
    db_path, src, out = need(plain, "database_path"), need(plain, "input_path"), need(plain, "output_path")
    rec = pycolmap.Reconstruction(src)
    db = pycolmap.Database.open(db_path)
    cache_options = pycolmap.DatabaseCacheOptions()
    cache_options.min_num_matches = mapping.min_num_matches
    cache_options.ignore_watermarks = mapping.ignore_watermarks
    cache = pycolmap.DatabaseCache.create(db, cache_options)
    mapper = pycolmap.IncrementalMapper(cache)
    mapper.begin_reconstruction(rec)
    options = mapping.get_mapper()
    tried = added = 0
    for image_id in sorted(rec.images):
        if rec.images[image_id].has_pose:
            continue
        tried += 1
        print(f"Registering image #{image_id} (num_reg_frames={rec.num_reg_frames()})", flush=True)
        if mapper.register_next_image(options, image_id):
            added += 1
    mapper.end_reconstruction(False)
    db.close()
    print(f"vq3d-pycolmap: registered {added} of {tried} image(s) into the model", flush=True)
    os.makedirs(out, exist_ok=True)
    rec.write(out)


def triangulate(pycolmap, plain, mapping):
    """COLMAP's `point_triangulator` with its defaults (see the header)."""
    db_path, src, out = need(plain, "database_path"), need(plain, "input_path"), need(plain, "output_path")
    rec = pycolmap.Reconstruction(src)
    before = rec.num_points3D()
    os.makedirs(out, exist_ok=True)
    rec = pycolmap.triangulate_points(rec, db_path, need(plain, "image_path"), out, clear_points=False,
                                      options=mapping, refine_intrinsics=False)
    print(f"vq3d-pycolmap: {before} -> {rec.num_points3D()} points", flush=True)
    rec.write(out)


def need(plain, key):
    if key not in plain:
        fail(f"--{key} is required for --stage {plain.get('stage')}")
    return plain[key]


def main():
    plain, opts = parse_args(sys.argv[1:])
    stage = plain.get("stage")
    if stage == "probe":
        import pycolmap

        probe(pycolmap)
        return
    # COLMAP's C++ log goes to stderr; join it to stdout (same order as printed).
    os.dup2(1, 2)
    import pycolmap

    matcher = plain.get("matcher", "sequential")
    mapper = plain.get("mapper", "incremental")
    objs = option_objects(pycolmap, matcher, mapper)
    for name, value in opts:
        apply(objs, name, value)
    device = pycolmap.Device.cpu
    print(f"vq3d-pycolmap: pycolmap {pycolmap.__version__}, stage {stage}", flush=True)
    if stage == "bundle_adjust":
        bundle_adjust(pycolmap, plain, objs["mapping"])
        return
    if stage in ("register", "triangulate"):
        (register_images if stage == "register" else triangulate)(pycolmap, plain, objs["mapping"])
        settle_database(need(plain, "database_path"))
        return
    db = need(plain, "database_path")
    if stage == "features":
        names = read_list(plain["image_list_path"]) if "image_list_path" in plain else []
        modes = {"auto": "AUTO", "single": "SINGLE", "per_folder": "PER_FOLDER", "per_image": "PER_IMAGE"}
        mode = modes.get(plain.get("camera_mode", "single"))
        if mode is None:
            fail(f"--camera_mode {plain['camera_mode']!r}: one of {', '.join(modes)}")
        pycolmap.extract_features(db, need(plain, "image_path"), image_names=names,
                                  camera_mode=getattr(pycolmap.CameraMode, mode),
                                  reader_options=objs["reader"], extraction_options=objs["extraction"],
                                  device=device)
    elif stage == "matching":
        match = pycolmap.match_sequential if matcher == "sequential" else pycolmap.match_exhaustive
        match(db, matching_options=objs["matching"], pairing_options=objs["pairing"],
              verification_options=objs["verification"], device=device)
        pairing = objs["pairing"]
        if (matcher == "sequential" and plain.get("sequential_pairs") == "3.8" and pairing.quadratic_overlap
                and pairing.overlap > 1):
            import copy
            linear = copy.deepcopy(pairing)
            linear.quadratic_overlap = False
            linear.loop_detection = False
            linear.overlap = pairing.overlap - 1
            print(f"vq3d-pycolmap: linear pass over the next {linear.overlap} images (COLMAP 3.8's "
                  f"quadratic overlap {pairing.overlap} pairs)", flush=True)
            pycolmap.match_sequential(db, matching_options=objs["matching"], pairing_options=linear,
                                      verification_options=objs["verification"], device=device)
    elif stage == "import_pairs":
        pairing = pycolmap.ImportedPairingOptions()
        pairing.match_list_path = need(plain, "match_list_path")
        pycolmap.match_image_pairs(db, matching_options=objs["matching"], pairing_options=pairing,
                                   verification_options=objs["verification"], device=device)
    elif stage == "mapping":
        out = need(plain, "output_path")
        os.makedirs(out, exist_ok=True)
        if "image_list_path" in plain:
            objs["mapping"].image_names = read_list(plain["image_list_path"])
        if mapper == "incremental":
            recs = pycolmap.incremental_mapping(db, need(plain, "image_path"), out, options=objs["mapping"])
        else:
            recs = pycolmap.global_mapping(db, need(plain, "image_path"), out, options=objs["mapping"])
        if not recs:
            fail("the mapper made no model (too few verified matches?)")
        # COLMAP 4 may register a frame in more than one sub-model: a failed first start can
        # leave a small model whose frames all reappear in a later, larger one (seen here: a
        # 5-frame model beside the full 60-frame one, in one run of three). Such a model adds
        # nothing and would be registered to the scan twice, so it is dropped, and said so.
        frames = {k: set(recs[k].reg_image_ids()) for k in recs}
        keep = []
        for k in sorted(recs):
            bigger = [j for j in recs if j != k and frames[k] <= frames[j]
                      and (len(frames[j]) > len(frames[k]) or j < k)]
            if bigger:
                print(f"vq3d-pycolmap: dropped a sub-model of {len(frames[k])} registered images: "
                      f"all of them are in a larger one", flush=True)
            else:
                keep.append(k)
        # Each sub-model in its own folder 0..n-1, in the order pycolmap numbered them; write
        # them ourselves so that the folder holds exactly what was returned.
        recs = {k: recs[k] for k in keep}
        for i, k in enumerate(keep):
            d = os.path.join(out, str(i))
            os.makedirs(d, exist_ok=True)
            recs[k].write(d)
            print(f"vq3d-pycolmap: model {i}: {recs[k].num_reg_images()} registered images, "
                  f"{recs[k].num_points3D()} points", flush=True)
        for name in os.listdir(out):
            # A numbered folder pycolmap wrote but did not return is not a result.
            if name.isdigit() and int(name) >= len(recs):
                import shutil

                shutil.rmtree(os.path.join(out, name))
    else:
        fail(f"--stage {stage!r}: one of probe, features, matching, import_pairs, mapping, register, triangulate, "
             "bundle_adjust")
    settle_database(db)


if __name__ == "__main__":
    main()
