//! A real Slurm cluster on this machine: munged, slurmctld and slurmd (Debian 12's packages,
//! installed by docker/install-deps.sh) on 127.0.0.1 with a generated slurm.conf, state and
//! spool in a temporary folder and free ports. `docker/slurm/submit.sh` submits the job array
//! over two synthetic clips and the `afterany` summary job; the test waits (bounded), checks
//! the summary the summary job wrote, and the Drop guard stops every daemon it started, also
//! when an assertion fails. Then one more array task (and its summary job) runs through the
//! container (`VQ3D_RUNNER=docker`, the image tests/docker.rs builds; see docker_support),
//! skipped without a Docker engine unless `VQ3D_REQUIRE_DOCKER=1`. Needs root (as CI and
//! these machines run).

mod common;
mod docker_support;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn have(cmd: &str) -> bool {
    Command::new("sh").arg("-c").arg(format!("command -v {cmd}")).output().is_ok_and(|o| o.status.success())
}

/// Daemons started by the test, stopped on drop (SIGTERM, then SIGKILL after 5 s).
struct Cluster {
    dir: tempfile::TempDir,
    conf: PathBuf,
    daemons: Vec<(&'static str, Child)>,
}

impl Drop for Cluster {
    fn drop(&mut self) {
        // Jobs first (their processes belong to slurmd), then the daemons in reverse order.
        let _ = Command::new("scancel").arg("--full").arg("--user=root").env("SLURM_CONF", &self.conf).output();
        for (name, child) in self.daemons.iter_mut().rev() {
            let pid = child.id() as i32;
            unsafe {
                libc::kill(pid, libc::SIGTERM);
            }
            let t0 = Instant::now();
            loop {
                match child.try_wait() {
                    Ok(Some(_)) => break,
                    _ if t0.elapsed() > Duration::from_secs(5) => {
                        eprintln!("slurm test: {name} ignored SIGTERM, killing it");
                        let _ = child.kill();
                        let _ = child.wait();
                        break;
                    }
                    _ => std::thread::sleep(Duration::from_millis(50)),
                }
            }
        }
        if std::thread::panicking() {
            for log in ["slurmctld.log", "slurmd.log", "munged.log"] {
                let p = self.dir.path().join(log);
                let text = std::fs::read_to_string(&p).unwrap_or_default();
                let tail: Vec<&str> = text.lines().rev().take(20).collect();
                eprintln!(
                    "--- {} (last lines)\n{}",
                    p.display(),
                    tail.into_iter().rev().collect::<Vec<_>>().join("\n")
                );
            }
        }
    }
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

fn wait_for(what: &str, timeout: Duration, mut ok: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !ok() {
        assert!(t0.elapsed() < timeout, "timed out after {timeout:?} waiting for {what}");
        std::thread::sleep(Duration::from_millis(200));
    }
}

impl Cluster {
    fn slurm(&self, cmd: &str) -> Command {
        let mut c = Command::new(cmd);
        c.env("SLURM_CONF", &self.conf);
        c
    }

    fn start() -> Cluster {
        let dir = tempfile::Builder::new().prefix("vq3d-slurm-").tempdir().unwrap();
        let d = dir.path();
        for sub in ["state", "spool", "munge"] {
            std::fs::create_dir_all(d.join(sub)).unwrap();
        }
        let mut key = vec![0u8; 1024];
        std::io::Read::read_exact(&mut std::fs::File::open("/dev/urandom").unwrap(), &mut key).unwrap();
        let key_path = d.join("munge/munge.key");
        std::fs::write(&key_path, key).unwrap();
        set_mode(&key_path, 0o400);
        set_mode(&d.join("munge"), 0o700);
        let socket = d.join("munge/munge.sock");
        let (ctld_port, d_port) = (free_port(), free_port());
        let conf = d.join("slurm.conf");
        let p = |s: &str| d.join(s).display().to_string();
        std::fs::write(
            &conf,
            format!(
                "ClusterName=vq3dtest\nSlurmctldHost=localhost(127.0.0.1)\nSlurmctldPort={ctld_port}\n\
                 SlurmdPort={d_port}\nSlurmUser=root\nSlurmdUser=root\nAuthType=auth/munge\nCredType=cred/munge\n\
                 AuthInfo=socket={sock}\nProctrackType=proctrack/linuxproc\nTaskPlugin=task/none\n\
                 JobAcctGatherType=jobacct_gather/none\nSelectType=select/cons_tres\nSelectTypeParameters=CR_Core\n\
                 MpiDefault=none\nReturnToService=2\nStateSaveLocation={state}\nSlurmdSpoolDir={spool}\n\
                 SlurmctldPidFile={ctldpid}\nSlurmdPidFile={dpid}\nSlurmctldLogFile={ctldlog}\nSlurmdLogFile={dlog}\n\
                 SchedulerType=sched/backfill\nNodeName=localhost NodeAddr=127.0.0.1 CPUs=2 State=UNKNOWN\n\
                 PartitionName=debug Nodes=localhost Default=YES MaxTime=INFINITE State=UP\n",
                sock = socket.display(),
                state = p("state"),
                spool = p("spool"),
                ctldpid = p("slurmctld.pid"),
                dpid = p("slurmd.pid"),
                ctldlog = p("slurmctld.log"),
                dlog = p("slurmd.log"),
            ),
        )
        .unwrap();
        let mut cluster = Cluster { conf: conf.clone(), dir, daemons: Vec::new() };
        let d = cluster.dir.path().to_owned();
        let quiet = |c: &mut Command| {
            c.stdin(Stdio::null()).stdout(Stdio::null()).stderr(Stdio::null());
        };
        let mut munged = Command::new("munged");
        munged.args(["-F", "-f"]).arg(format!("--key-file={}", key_path.display()));
        munged.arg(format!("--socket={}", socket.display()));
        munged.arg(format!("--pid-file={}", d.join("munged.pid").display()));
        munged.arg(format!("--log-file={}", d.join("munged.log").display()));
        munged.arg(format!("--seed-file={}", d.join("munged.seed").display()));
        quiet(&mut munged);
        cluster.daemons.push(("munged", munged.spawn().expect("cannot start munged")));
        wait_for("the munge socket", Duration::from_secs(20), || socket.exists());
        let mut ctld = cluster.slurm("slurmctld");
        ctld.arg("-D").arg("-f").arg(&conf);
        quiet(&mut ctld);
        cluster.daemons.push(("slurmctld", ctld.spawn().expect("cannot start slurmctld")));
        let mut slurmd = cluster.slurm("slurmd");
        slurmd.arg("-D").arg("-f").arg(&conf).args(["-N", "localhost"]);
        quiet(&mut slurmd);
        cluster.daemons.push(("slurmd", slurmd.spawn().expect("cannot start slurmd")));
        wait_for("node localhost to be idle", Duration::from_secs(60), || {
            let out = cluster.slurm("sinfo").args(["-h", "-N", "-o", "%T"]).output();
            out.is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "idle")
        });
        cluster
    }
}

fn set_mode(p: &Path, mode: u32) {
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(p, std::fs::Permissions::from_mode(mode)).unwrap();
}

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn slurm_array_and_afterany_summary() {
    if !common::require_colmap("slurm_array_and_afterany_summary") {
        return;
    }
    let required = std::env::var("VQ3D_REQUIRE_COLMAP").is_ok_and(|v| v == "1");
    for cmd in ["munged", "slurmctld", "slurmd", "sbatch", "squeue", "sinfo"] {
        if !have(cmd) {
            assert!(!required, "`{cmd}` is required (VQ3D_REQUIRE_COLMAP=1); docker/install-deps.sh installs it");
            eprintln!("SKIP slurm_array_and_afterany_summary: `{cmd}` not found");
            return;
        }
    }
    if unsafe { libc::geteuid() } != 0 {
        assert!(!required, "the Slurm test runs its daemons as root");
        eprintln!("SKIP slurm_array_and_afterany_summary: not root");
        return;
    }
    let clips = [common::batch_clip("batch_s1", 21), common::batch_clip("batch_s2", 22)];
    let work = tempfile::Builder::new().prefix("vq3d-slurm-work-").tempdir().unwrap();
    let manifest = work.path().join("clips.toml");
    let mut text = String::from("[defaults]\nprofile = \"fast\"\nstages = [\"reconstruct\"]\n");
    for (i, c) in clips.iter().enumerate() {
        text += &format!("[[clip]]\nid = \"s{i}\"\nimages = \"{}\"\n", c.join("images").display());
    }
    std::fs::write(&manifest, text).unwrap();
    let out = work.path().join("out");

    let cluster = Cluster::start();
    let t0 = Instant::now();
    let sub = Command::new("bash")
        .arg(repo().join("docker/slurm/submit.sh"))
        .arg(&manifest)
        .arg(&out)
        .arg("--cpus-per-task=1")
        .env("SLURM_CONF", &cluster.conf)
        .env("VQ3D_BIN", common::bin())
        .current_dir(work.path())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&sub.stdout).into_owned();
    assert!(sub.status.success(), "submit.sh failed: {stdout}\n{}", String::from_utf8_lossy(&sub.stderr));
    let id = |what: &str| -> String {
        stdout
            .lines()
            .find_map(|l| l.strip_prefix(&format!("{what} ")))
            .unwrap_or_else(|| panic!("no `{what} JOB` line in {stdout}"))
            .trim()
            .to_string()
    };
    let (array, summary_job) = (id("array"), id("summary"));
    // The summary job waits on the array (afterany).
    let dep = cluster.slurm("scontrol").args(["show", "job", &summary_job]).output().unwrap();
    let dep = String::from_utf8_lossy(&dep.stdout).into_owned();
    assert!(dep.contains(&format!("Dependency=afterany:{array}")) || dep.contains("JobState=COMPLETED"), "{dep}");

    wait_for("the array and the summary job", Duration::from_secs(300), || {
        let q = cluster.slurm("squeue").args(["-h", "-o", "%i %T"]).output().unwrap();
        String::from_utf8_lossy(&q.stdout).trim().is_empty()
    });
    eprintln!("slurm: array + summary finished in {:.1} s", t0.elapsed().as_secs_f64());
    // Every array task and the summary job completed (exit 0).
    for job in [format!("{array}_0"), format!("{array}_1"), summary_job.clone()] {
        let s = cluster.slurm("scontrol").args(["show", "job", &job]).output().unwrap();
        let s = String::from_utf8_lossy(&s.stdout).into_owned();
        assert!(s.contains("JobState=COMPLETED") && s.contains("ExitCode=0:0"), "job {job}:\n{s}");
    }
    let logs: Vec<String> = std::fs::read_dir(out.join("slurm"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(logs.iter().filter(|n| n.starts_with("vq3d-batch-")).count(), 2, "{logs:?}");
    assert!(logs.iter().any(|n| n.starts_with("vq3d-summary-")), "{logs:?}");

    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let rows = s["clips"].as_array().unwrap();
    assert_eq!(rows.len(), 2, "{s:#}");
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r["id"], format!("s{i}"));
        assert_eq!(r["status"], "ok", "{r:#}");
        let frac = r["registered_fraction"].as_f64().unwrap();
        assert!(frac >= 0.8, "clip s{i}: registered fraction {frac}");
        // Each task ran with the CPUs Slurm gave it.
        let rec: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join(format!("s{i}/batch.json"))).unwrap()).unwrap();
        assert_eq!(rec["threads"], 1);
    }
    assert!(out.join("summary.csv").exists() && out.join("summary.md").exists());
    docker_array_task(&cluster, &clips[0].join("images"));
    chunked_on_slurm(&cluster);
    drop(cluster);
}

/// Chunked mapping across the cluster (docker/slurm/chunked.sh: the prepare job, an array of
/// one task per window, the merge job after the array) gives the model the one-process
/// chunked run gives on the same database: the same registered frames, centres within 1 mm.
fn chunked_on_slurm(cluster: &Cluster) {
    let clip = common::synth_clip("chunk-break", common::CLIP_BREAK);
    let images = clip.join("images");
    let gt = clip.join("gt/sparse/0");
    let prep = common::prepared("chunk-break-prepared-cam", &images, common::CUT_BREAK);
    let work = tempfile::Builder::new().prefix("vq3d-slurm-chunked-").tempdir().unwrap();
    let args = |ws: &Path| -> Vec<String> {
        // The prepared workspace is the binary's (tests/common): the cluster's windows too.
        let mut a: Vec<String> =
            vec!["--engine".into(), "colmap".into(), "--images".into(), images.display().to_string()];
        a.extend(["--workspace".into(), ws.display().to_string(), "--profile".into(), "fast".into()]);
        a.extend(common::CUT_BREAK_WINDOWS.iter().map(|s| s.to_string()));
        a
    };
    let local = work.path().join("local");
    common::copy_dir(&prep, &local);
    let mut a = vec!["reconstruct".to_string(), "--no-progress".into(), "--threads".into(), "1".into()];
    a.extend(["--parallel-chunks".into(), "1".into()]);
    a.extend(args(&local));
    common::run_ok(a);

    let ws = work.path().join("slurm-ws");
    common::copy_dir(&prep, &ws);
    let out = work.path().join("out");
    let t0 = Instant::now();
    let sub = Command::new("bash")
        .arg(repo().join("docker/slurm/chunked.sh"))
        .arg(&out)
        .arg("--cpus-per-task=1")
        .arg("--")
        .args(args(&ws))
        .env("SLURM_CONF", &cluster.conf)
        .env("VQ3D_BIN", common::bin())
        .current_dir(work.path())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&sub.stdout).into_owned();
    assert!(sub.status.success(), "chunked.sh failed: {stdout}\n{}", String::from_utf8_lossy(&sub.stderr));
    assert!(stdout.starts_with("prepare "), "{stdout}");
    let jobs = || std::fs::read_to_string(out.join("jobs.txt")).unwrap_or_default();
    wait_for("the chunked prepare, window and merge jobs", Duration::from_secs(600), || {
        let q = cluster.slurm("squeue").args(["-h", "-o", "%i %T"]).output().unwrap();
        jobs().contains("merge ") && String::from_utf8_lossy(&q.stdout).trim().is_empty()
    });
    eprintln!("slurm: chunked mapping finished in {:.1} s\n{}", t0.elapsed().as_secs_f64(), jobs());
    let merge_job = jobs().lines().find_map(|l| l.strip_prefix("merge ").map(str::to_string)).unwrap();
    let s = cluster.slurm("scontrol").args(["show", "job", merge_job.trim()]).output().unwrap();
    let s = String::from_utf8_lossy(&s.stdout).into_owned();
    assert!(s.contains("JobState=COMPLETED") && s.contains("ExitCode=0:0"), "merge job:\n{s}");
    let r_local = vq3d_colmap::pipeline::reconstruct::ReconstructReport::read(&local.join("report.json")).unwrap();
    let r_slurm = vq3d_colmap::pipeline::reconstruct::ReconstructReport::read(&ws.join("report.json")).unwrap();
    let (ml, ms) = (r_local.model.unwrap(), r_slurm.model.unwrap());
    assert_eq!(ms.registered_total, ml.registered_total);
    assert_eq!(ms.sub_models.len(), ml.sub_models.len());
    let d = common::centre_rmse_between(&ws, &local, &gt);
    eprintln!("slurm chunked vs one process: centres {:.3} mm apart (RMS)", 1000.0 * d);
    assert!(d < 1e-3, "Slurm chunked vs one process: centres {d} m apart");
}

/// One array task through the container (`VQ3D_RUNNER=docker`, the image tests/docker.rs
/// builds), as a cluster without the binary on a shared filesystem runs it: submit.sh counts
/// the clip in the container, the task and the summary job run there, on the bound folder.
/// Skipped without a Docker engine, unless `VQ3D_REQUIRE_DOCKER=1`.
fn docker_array_task(cluster: &Cluster, images: &Path) {
    let Some(engine) = docker_support::Engine::get("slurm_array_and_afterany_summary (task in the container)") else {
        return;
    };
    docker_support::build_image();
    // Everything the task reads or writes under the one folder it binds (at the same path).
    let work = tempfile::Builder::new().prefix("vq3d-slurm-docker-").tempdir().unwrap();
    let clip = work.path().join("clips/c0");
    std::fs::create_dir_all(&clip).unwrap();
    for e in std::fs::read_dir(images).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), clip.join(e.file_name())).unwrap();
    }
    let manifest = work.path().join("clips.toml");
    std::fs::write(
        &manifest,
        format!(
            "[defaults]\nprofile = \"fast\"\nstages = [\"reconstruct\"]\n[[clip]]\nid = \"c0\"\nimages = \"{}\"\n",
            clip.display()
        ),
    )
    .unwrap();
    let out = work.path().join("out");
    let t0 = Instant::now();
    let sub = Command::new("bash")
        .arg(repo().join("docker/slurm/submit.sh"))
        .arg(&manifest)
        .arg(&out)
        .arg("--cpus-per-task=1")
        .env("SLURM_CONF", &cluster.conf)
        .env("VQ3D_RUNNER", "docker")
        .env("VQ3D_IMAGE", docker_support::IMAGE)
        .env("VQ3D_BIND", work.path())
        .current_dir(work.path())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&sub.stdout).into_owned();
    assert!(sub.status.success(), "submit.sh (docker) failed: {stdout}\n{}", String::from_utf8_lossy(&sub.stderr));
    let id = |what: &str| -> String {
        let line = stdout.lines().find_map(|l| l.strip_prefix(&format!("{what} ")));
        line.unwrap_or_else(|| panic!("no `{what} JOB` line in {stdout}")).trim().to_string()
    };
    let (array, summary_job) = (id("array"), id("summary"));
    wait_for("the docker array task and its summary job", Duration::from_secs(300), || {
        let q = cluster.slurm("squeue").args(["-h", "-o", "%i %T"]).output().unwrap();
        String::from_utf8_lossy(&q.stdout).trim().is_empty()
    });
    eprintln!("slurm: the task and the summary through the container took {:.1} s", t0.elapsed().as_secs_f64());
    for job in [format!("{array}_0"), summary_job] {
        let s = cluster.slurm("scontrol").args(["show", "job", &job]).output().unwrap();
        let s = String::from_utf8_lossy(&s.stdout).into_owned();
        let log = std::fs::read_dir(out.join("slurm"))
            .map(|d| d.flatten().map(|e| std::fs::read_to_string(e.path()).unwrap_or_default()).collect::<String>())
            .unwrap_or_default();
        assert!(s.contains("JobState=COMPLETED") && s.contains("ExitCode=0:0"), "job {job}:\n{s}\nlogs:\n{log}");
    }
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let rows = s["clips"].as_array().unwrap();
    assert_eq!(rows.len(), 1, "{s:#}");
    assert_eq!(rows[0]["id"], "c0");
    assert_eq!(rows[0]["status"], "ok", "{:#}", rows[0]);
    let frac = rows[0]["registered_fraction"].as_f64().unwrap();
    assert!(frac >= 0.8, "clip c0 in the container: registered fraction {frac}");
    let rec: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("c0/batch.json")).unwrap()).unwrap();
    assert_eq!(rec["threads"], 1, "the task ran with the CPUs Slurm gave it");
    // The task's container and the summary's are gone (docker run --rm in the scripts).
    let left = docker_support::docker(["ps", "-a", "-q", "--filter", &format!("ancestor={}", docker_support::IMAGE)]);
    assert!(
        left.status.success() && left.stdout.is_empty(),
        "containers left: {}",
        String::from_utf8_lossy(&left.stdout)
    );
    drop(engine);
}
