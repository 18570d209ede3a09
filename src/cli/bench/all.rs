//! `facetwin bench all`: every native benchmark, one after the other, each measured program run as
//! a child of this one (its wall time and peak memory its own), from the repository root (the
//! scenarios are `examples/*.json`; the sample data as `facetwin data where` finds it).
//!
//! Each benchmark writes `NAME.json` (a [`BenchmarkReport`]) into `--out`; the work files go to
//! `--out`/work/NAME, emptied first, so that nothing is reused from an earlier run (a ROM
//! training would otherwise take its stored solves). A failed benchmark is reported and the
//! others still run; the command then fails naming it.

use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use clap::Args;

use crate::app::bench::report::{commit, summarise, this_command, BenchmarkReport, Figure};
use crate::fem::inp::ccx::{run_measured, Measured};
use crate::imaging::samples;
use crate::{Error, Result};

/// Command-line arguments from strings and paths.
macro_rules! argv {
    ($($arg:expr),* $(,)?) => { [$(OsString::from($arg)),*] };
}

#[derive(Args, Debug, Clone)]
pub struct AllArgs {
    /// Folder of the reports (one JSON file per benchmark and summary.json).
    #[arg(long, default_value = "out/bench")]
    pub out: PathBuf,
    /// Run only these benchmarks (comma-separated names; see --list).
    #[arg(long, value_delimiter = ',')]
    pub only: Vec<String>,
    /// Leave these benchmarks out (comma-separated names).
    #[arg(long, value_delimiter = ',')]
    pub skip: Vec<String>,
    /// The solver benchmark's full C3D20R reference series (12x12x2, 24x24x4, 36x36x6); the
    /// finest mesh alone runs ccx for about a quarter of an hour on 2 cores, so by default the
    /// series stops at 24x24x4.
    #[arg(long)]
    pub full_reference: bool,
    /// List the benchmarks, what they measure and how long they take, then stop.
    #[arg(long)]
    pub list: bool,
}

/// One benchmark of the all-run.
struct Benchmark {
    name: &'static str,
    about: &'static str,
    /// Its wall time on the project's 2-core machine, quiet to loaded, for the progress line.
    typical: &'static str,
    run: fn(&mut Stage) -> Result<()>,
}

const BENCHMARKS: [Benchmark; 8] = [
    Benchmark {
        name: "rom",
        about: crate::app::bench::rom::ABOUT,
        typical: "2 s",
        run: run_rom,
    },
    Benchmark {
        name: "model",
        about: "the generic face model from the MediaPipe canonical face: size, quality, time",
        typical: "1 s",
        run: run_model,
    },
    Benchmark {
        name: "fit-scan",
        about: "the generic model fitted to the sample surface scan with its 68 landmarks",
        typical: "3-10 s",
        run: run_fit_scan,
    },
    Benchmark {
        name: "fit-ct",
        about: "the generic model fitted to the sample head CT, no landmarks (image fit, then \
                surface fit)",
        typical: "20-50 s",
        run: run_fit_ct,
    },
    Benchmark {
        name: "register",
        about: "B-spline registration of a known synthetic warp of the full-resolution CT, \
                facetwin against elastix on the same pair",
        typical: "0.5-1.5 min",
        run: run_register,
    },
    Benchmark {
        name: "scenario",
        about: "the cheek-thread scenario on the default model: one solve and the 26-value \
                sweep 0..20 N, against the issue's time bounds",
        typical: "1-2.5 min",
        run: run_scenario,
    },
    Benchmark {
        name: "solver",
        about: "the FE solver against CalculiX on the Yeoh slab deck (46 x 46 x 8 C3D8), both \
                against a ccx C3D20R reference",
        typical: "2-4 min",
        run: run_solver,
    },
    Benchmark {
        name: "rom-train",
        about: "a one-thread ROM trained from FE solves (26-state sweep, at most 7 training \
                states, 19 held out), then validated on 19 fresh random forces",
        typical: "4-12 min",
        run: run_rom_train,
    },
];

/// Where a benchmark runs and what it has recorded so far.
struct Stage<'a> {
    args: &'a AllArgs,
    exe: PathBuf,
    /// Its own work folder, emptied before it starts.
    work: PathBuf,
    /// The folder of the shared generic model (built once, by `model` or the first fit).
    model_dir: PathBuf,
    commands: Vec<String>,
    figures: Vec<Figure>,
    details: serde_json::Map<String, serde_json::Value>,
}

/// A finished child: its measurement and the JSON it printed (Null when none).
struct Child {
    measured: Measured,
    json: serde_json::Value,
}

impl Stage<'_> {
    /// Runs `facetwin ARGS` as a child (stderr shown, stdout kept in the work folder) and
    /// records the command. Fails when the child fails.
    fn facetwin(&mut self, label: &str, args: &[OsString]) -> Result<Child> {
        let shown: Vec<String> = args
            .iter()
            .map(|a| a.to_string_lossy().into_owned())
            .collect();
        self.commands.push(format!("facetwin {}", shown.join(" ")));
        std::fs::create_dir_all(&self.work).map_err(|e| Error::io(&self.work, e))?;
        let stdout_path = self.work.join(format!("{label}.stdout"));
        let stdout = std::fs::File::create(&stdout_path).map_err(|e| Error::io(&stdout_path, e))?;
        let mut command = Command::new(&self.exe);
        command
            .args(args)
            .stdin(Stdio::null())
            .stdout(stdout)
            .stderr(Stdio::inherit());
        let measured = with_heartbeat(label, || run_measured(&mut command))?;
        let text = std::fs::read_to_string(&stdout_path).unwrap_or_default();
        if !measured.success {
            return Err(Error::Invalid(format!(
                "`facetwin {}` failed (exit {:?}; its messages are above, its output in {})",
                shown.join(" "),
                measured.exit_code,
                stdout_path.display()
            )));
        }
        self.details.insert(
            format!("{label}_wall_seconds"),
            measured.wall_seconds.into(),
        );
        self.details.insert(
            format!("{label}_peak_rss_mib"),
            (measured.peak_rss_kib as f64 / 1024.0).into(),
        );
        Ok(Child {
            measured,
            json: parse_output(&text),
        })
    }

    /// The generic model's file, built with `facetwin model generic` when not there yet.
    fn generic_model(&mut self) -> Result<PathBuf> {
        let path = self.model_dir.join("generic.json");
        if !path.is_file() {
            std::fs::create_dir_all(&self.model_dir).map_err(|e| Error::io(&self.model_dir, e))?;
            self.facetwin(
                "model-generic",
                &argv!["model", "generic", "--out", &path, "--json"],
            )?;
        }
        Ok(path)
    }

    fn figure(&mut self, figure: Figure) {
        self.figures.push(figure);
    }
}

/// Seconds between the progress lines of a running child (its own progress output is off with
/// `--json`).
const HEARTBEAT_SECONDS: u64 = 30;

/// Runs `work`, printing a line with the elapsed time every [`HEARTBEAT_SECONDS`] meanwhile.
fn with_heartbeat<T>(label: &str, work: impl FnOnce() -> T) -> T {
    let done = AtomicBool::new(false);
    std::thread::scope(|scope| {
        scope.spawn(|| {
            let start = Instant::now();
            let mut next = HEARTBEAT_SECONDS;
            while !done.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(200));
                if start.elapsed().as_secs() >= next {
                    eprintln!("bench: {label} running, {next} s");
                    next += HEARTBEAT_SECONDS;
                }
            }
        });
        let outcome = work();
        done.store(true, Ordering::Relaxed);
        outcome
    })
}

/// The JSON a command printed: the whole output, or its last line that is a JSON object.
fn parse_output(text: &str) -> serde_json::Value {
    serde_json::from_str(text.trim())
        .ok()
        .or_else(|| {
            text.lines()
                .rev()
                .filter(|l| l.trim_start().starts_with('{'))
                .find_map(|l| serde_json::from_str(l).ok())
        })
        .unwrap_or(serde_json::Value::Null)
}

fn number(json: &serde_json::Value, pointer: &str) -> Option<f64> {
    json.pointer(pointer).and_then(serde_json::Value::as_f64)
}

/// The length of the list at `pointer`.
fn count(json: &serde_json::Value, pointer: &str) -> Option<f64> {
    json.pointer(pointer)
        .and_then(serde_json::Value::as_array)
        .map(|list| list.len() as f64)
}

fn read_json(path: &Path) -> Result<serde_json::Value> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| Error::Invalid(format!("{}: {e}", path.display())))
}

/// A scenario of `examples/`, which the all-run reads from the repository root.
fn example(name: &str) -> Result<PathBuf> {
    let path = PathBuf::from("examples").join(name);
    if path.is_file() {
        Ok(path)
    } else {
        Err(Error::Invalid(format!(
            "{} not found: run `facetwin bench` from the repository root (./build.sh bench)",
            path.display()
        )))
    }
}

pub fn run(args: &AllArgs) -> Result<()> {
    let unknown: Vec<&String> = args
        .only
        .iter()
        .chain(&args.skip)
        .filter(|n| !BENCHMARKS.iter().any(|b| b.name == n.as_str()))
        .collect();
    if !unknown.is_empty() {
        return Err(Error::Invalid(format!(
            "unknown benchmark {unknown:?}; the benchmarks are {}",
            names().join(", ")
        )));
    }
    if args.list {
        for b in &BENCHMARKS {
            println!("{:10} {} (about {} on 2 cores)", b.name, b.about, b.typical);
        }
        return Ok(());
    }
    let chosen: Vec<&Benchmark> = BENCHMARKS
        .iter()
        .filter(|b| args.only.is_empty() || args.only.iter().any(|n| n == b.name))
        .filter(|b| !args.skip.iter().any(|n| n == b.name))
        .collect();
    prepare_out(args)?;
    let exe = std::env::current_exe().map_err(|e| Error::io("current executable", e))?;
    let clock = Instant::now();
    let mut failed = Vec::new();
    for (i, benchmark) in chosen.iter().enumerate() {
        eprintln!(
            "\nbench [{}/{}] {}: {} (about {} on 2 cores; {:.0} s so far)",
            i + 1,
            chosen.len(),
            benchmark.name,
            benchmark.about,
            benchmark.typical,
            clock.elapsed().as_secs_f64()
        );
        let report = run_one(args, &exe, benchmark)?;
        match &report.error {
            None => eprintln!(
                "bench [{}/{}] {}: done in {:.1} s",
                i + 1,
                chosen.len(),
                benchmark.name,
                report.wall_seconds
            ),
            Some(error) => {
                eprintln!(
                    "bench [{}/{}] {}: FAILED: {error}",
                    i + 1,
                    chosen.len(),
                    benchmark.name
                );
                failed.push(benchmark.name);
            }
        }
    }
    let summary = summarise(&args.out, &this_command())?;
    eprintln!(
        "\nbench: {} benchmarks in {:.0} s; reports in {}, summary {}",
        chosen.len(),
        clock.elapsed().as_secs_f64(),
        args.out.display(),
        summary.display()
    );
    println!("{}", summary.display());
    if failed.is_empty() {
        Ok(())
    } else {
        Err(Error::Invalid(format!(
            "{} of {} benchmarks failed ({}); their reports in {} say why",
            failed.len(),
            chosen.len(),
            failed.join(", "),
            args.out.display()
        )))
    }
}

fn names() -> Vec<&'static str> {
    BENCHMARKS.iter().map(|b| b.name).collect()
}

/// Creates the report folder; a full run first removes the reports of an earlier one, so that
/// the summary is of one run only (a partial run keeps the others, each with its commit).
fn prepare_out(args: &AllArgs) -> Result<()> {
    std::fs::create_dir_all(&args.out).map_err(|e| Error::io(&args.out, e))?;
    if !(args.only.is_empty() && args.skip.is_empty()) {
        return Ok(());
    }
    let entries = std::fs::read_dir(&args.out).map_err(|e| Error::io(&args.out, e))?;
    for entry in entries.flatten() {
        let path = entry.path();
        if path.extension().is_some_and(|e| e == "json") {
            std::fs::remove_file(&path).map_err(|e| Error::io(&path, e))?;
        }
    }
    let model = args.out.join("work").join("model");
    if model.exists() {
        std::fs::remove_dir_all(&model).map_err(|e| Error::io(&model, e))?;
    }
    Ok(())
}

fn run_one(args: &AllArgs, exe: &Path, benchmark: &Benchmark) -> Result<BenchmarkReport> {
    let work = args.out.join("work").join(benchmark.name);
    if work.exists() {
        std::fs::remove_dir_all(&work).map_err(|e| Error::io(&work, e))?;
    }
    let mut stage = Stage {
        args,
        exe: exe.to_path_buf(),
        work,
        model_dir: args.out.join("work").join("model"),
        commands: Vec::new(),
        figures: Vec::new(),
        details: serde_json::Map::new(),
    };
    let started = crate::rom::train::now_utc();
    let clock = Instant::now();
    let outcome = (benchmark.run)(&mut stage);
    let report = BenchmarkReport {
        benchmark: benchmark.name.into(),
        about: benchmark.about.into(),
        commands: stage.commands,
        commit: commit(),
        started_utc: started,
        wall_seconds: clock.elapsed().as_secs_f64(),
        error: outcome.err().map(|e| e.to_string()),
        figures: stage.figures,
        details: serde_json::Value::Object(stage.details),
    };
    report.write(&args.out)?;
    Ok(report)
}

fn run_rom(stage: &mut Stage) -> Result<()> {
    let page_rom = stage.args.out.join("page-rom.ftr");
    stage.facetwin("page-rom", &argv!["bench", "page-rom", "--out", &page_rom])?;
    stage.commands.push(format!(
        "facetwin bench rom {} (in this process)",
        page_rom.display()
    ));
    let (figures, details) = crate::app::bench::rom::rom_figures(std::slice::from_ref(&page_rom))?;
    stage.figures.extend(figures);
    stage.details.insert("rom".into(), details);
    Ok(())
}

fn run_model(stage: &mut Stage) -> Result<()> {
    let path = stage.model_dir.join("generic.json");
    let child = stage.facetwin(
        "model-generic",
        &argv!["model", "generic", "--out", &path, "--json"],
    )?;
    let j = &child.json;
    stage.figure(Figure::alone("nodes", "1", number(j, "/nodes")));
    stage.figure(Figure::alone("hexahedra", "1", number(j, "/elements")));
    stage.figure(Figure::alone(
        "min scaled Jacobian",
        "1",
        number(j, "/min_scaled_jacobian"),
    ));
    stage.figure(Figure::alone(
        "elements below the scaled-Jacobian threshold",
        "1",
        number(j, "/elements_below_threshold"),
    ));
    stage.figure(Figure::alone(
        "build time (without writing)",
        "s",
        number(j, "/build_seconds"),
    ));
    stage.details.insert("model_generic".into(), child.json);
    Ok(())
}

/// The fit's time bound and its skin bounds (mm): p95 and the Hausdorff distance both ways.
const FIT_SECONDS_TARGET: f64 = 60.0;
const SKIN_P95_TARGET_MM: f64 = 1.0;
const SKIN_HAUSDORFF_TARGET_MM: f64 = 2.0;

fn run_fit_scan(stage: &mut Stage) -> Result<()> {
    let model = stage.generic_model()?;
    let skin = samples::require(samples::JAMES_OBJ)?;
    let landmarks = samples::require(samples::JAMES_LJSON)?;
    let (fit, qa) = (stage.work.join("fit.json"), stage.work.join("qa.json"));
    let child = stage.facetwin(
        "fit",
        &argv![
            "model",
            "fit",
            "--model",
            &model,
            "--skin",
            &skin,
            "--landmarks",
            &landmarks,
            "--out",
            &fit,
            "--report",
            &qa,
            "--json",
        ],
    )?;
    let report = read_json(&qa)?;
    fit_figures(stage, &report, child.measured.wall_seconds);
    stage.details.insert("qa".into(), slim_qa(report));
    Ok(())
}

fn run_fit_ct(stage: &mut Stage) -> Result<()> {
    let model = stage.generic_model()?;
    let ct = samples::require(samples::CRANIUM_CT)?;
    let (fit, qa) = (
        stage.work.join("fit_ct.json"),
        stage.work.join("qa_ct.json"),
    );
    let child = stage.facetwin(
        "fit",
        &argv![
            "model", "fit", "--model", &model, "--ct", &ct, "--out", &fit, "--report", &qa,
            "--json",
        ],
    )?;
    let report = read_json(&qa)?;
    stage.figure(Figure::against(
        "bone-attached nodes within 2 mm of the bone, where the CT shows bone under them",
        "%",
        number(&report, "/bone_within_2mm_percent"),
        "target",
        Some(100.0),
    ));
    stage.figure(Figure::alone(
        "the same, counting the nodes where the CT shows no bone",
        "%",
        number(&report, "/bone_within_2mm_percent_counting_no_bone_shown"),
    ));
    stage.figure(Figure::alone(
        "nodes put on the bone, largest distance to it after the repair",
        "mm",
        number(&report, "/bone_distance_paired_mm/max"),
    ));
    fit_figures(stage, &report, child.measured.wall_seconds);
    stage.details.insert("qa".into(), slim_qa(report));
    Ok(())
}

/// The skin, element and time figures every fit has.
fn fit_figures(stage: &mut Stage, report: &serde_json::Value, wall: f64) {
    stage.figure(Figure::against(
        "skin, model to patient, p95",
        "mm",
        number(report, "/skin_distance_mm/p95"),
        "target",
        Some(SKIN_P95_TARGET_MM),
    ));
    stage.figure(Figure::against(
        "skin, Hausdorff distance both ways over the face",
        "mm",
        number(report, "/skin_hausdorff_both_ways_mm"),
        "target",
        Some(SKIN_HAUSDORFF_TARGET_MM),
    ));
    stage.figure(Figure::alone(
        "min scaled Jacobian after the repair (every element valid when > 0)",
        "1",
        number(report, "/min_scaled_jacobian"),
    ));
    stage.figure(Figure::against(
        "whole fit, wall",
        "s",
        Some(wall),
        "target",
        Some(FIT_SECONDS_TARGET),
    ));
}

/// The QA report without its per-node lists (which the fit's own files keep).
fn slim_qa(mut report: serde_json::Value) -> serde_json::Value {
    if let Some(map) = report.as_object_mut() {
        map.retain(|_, v| !matches!(v, serde_json::Value::Array(a) if a.len() > 50));
    }
    report
}

fn run_register(stage: &mut Stage) -> Result<()> {
    let dir = stage.work.clone();
    let child = stage.facetwin(
        "bench-register",
        &argv![
            "bench",
            "register",
            "--halvings",
            "0",
            "--out",
            &dir,
            "--json"
        ],
    )?;
    let j = &child.json;
    let pairs = [
        (
            "mean error of the recovered field over the head",
            "/mean_error_mm",
            "mm",
        ),
        ("99th percentile of the error", "/p95_p99_error_mm/1", "mm"),
        ("largest error", "/max_error_mm", "mm"),
        ("registration time", "/seconds", "s"),
    ];
    for (name, pointer, unit) in pairs {
        stage.figure(Figure::against(
            &format!("{name}, facetwin"),
            unit,
            number(j, &format!("/facetwin{pointer}")),
            "elastix 5.0.1, same pair, same grid and metric",
            number(j, &format!("/elastix{pointer}")),
        ));
    }
    stage.details.insert("bench_register".into(), child.json);
    Ok(())
}

/// The time bounds of one scenario solve and of the 26-value sweep (s).
const SOLVE_SECONDS_TARGET: f64 = 10.0;
const SWEEP_SECONDS_TARGET: f64 = 60.0;

fn run_scenario(stage: &mut Stage) -> Result<()> {
    let scenario = example("cheek-thread.json")?;
    let (solve_dir, sweep_dir) = (stage.work.join("solve"), stage.work.join("sweep"));
    let solve = stage.facetwin(
        "solve",
        &argv!["solve", &scenario, "--out", &solve_dir, "--json"],
    )?;
    stage.figure(Figure::against(
        "cheek-thread solve (gravity + 2 N), wall",
        "s",
        Some(solve.measured.wall_seconds),
        "target",
        Some(SOLVE_SECONDS_TARGET),
    ));
    stage.figure(Figure::alone(
        "cheek-thread solve, peak resident memory",
        "MiB",
        Some(solve.measured.peak_rss_kib as f64 / 1024.0),
    ));
    let sweep = stage.facetwin(
        "sweep",
        &argv![
            "sweep",
            &scenario,
            "--param",
            "thread1.force=0:20:26",
            "--out",
            &sweep_dir,
            "--json",
        ],
    )?;
    stage.figure(Figure::against(
        "cheek-thread sweep 0..20 N, 26 values, wall",
        "s",
        Some(sweep.measured.wall_seconds),
        "target",
        Some(SWEEP_SECONDS_TARGET),
    ));
    stage.details.insert("solve".into(), solve.json);
    stage.details.insert(
        "sweep_seconds_reported".into(),
        sweep.json.get("seconds").cloned().unwrap_or_default(),
    );
    Ok(())
}

fn run_solver(stage: &mut Stage) -> Result<()> {
    let dir = stage.work.clone();
    let mut command = Vec::from(argv!["bench", "solver", "--out", &dir]);
    if !stage.args.full_reference {
        command.extend(argv![
            "--reference-cells",
            "12,12,2",
            "--reference-cells",
            "24,24,4"
        ]);
    }
    let child = stage.facetwin("bench-solver", &command)?;
    let j = &child.json;
    let reference = j
        .pointer("/reference/series")
        .and_then(|s| s.as_array())
        .and_then(|s| s.last())
        .and_then(|r| r.get("cells"))
        .map_or("none".into(), |c| c.to_string());
    let peer = "ccx 2.20 C3D8, same deck, same run";
    stage.figure(Figure::against(
        "slab solve, wall, facetwin",
        "s",
        number(j, "/facetwin/wall_seconds"),
        peer,
        number(j, "/ccx/wall_seconds"),
    ));
    stage.figure(Figure::against(
        "slab solve, peak resident memory, facetwin",
        "MiB",
        number(j, "/facetwin/peak_rss_mib"),
        peer,
        number(j, "/ccx/peak_rss_mib"),
    ));
    for (name, key) in [
        ("top-centre deflection", "error_centre_uz"),
        ("work of the load", "error_load_work"),
    ] {
        stage.figure(Figure::against(
            &format!("|relative error| of the {name} against ccx C3D20R {reference}, facetwin"),
            "1",
            number(j, &format!("/facetwin/{key}")).map(f64::abs),
            peer,
            number(j, &format!("/ccx/{key}")).map(f64::abs),
        ));
    }
    stage.details.insert("bench_solver".into(), child.json);
    Ok(())
}

/// The bounds on the one-thread ROM: training solves, held-out error (mm), training
/// time (s) and file size (bytes).
const TRAINING_SOLVES_TARGET: f64 = 7.0;
const ROM_ERROR_TARGET_MM: f64 = 0.01;
const TRAINING_SECONDS_TARGET: f64 = 120.0;
const ROM_SIZE_TARGET_BYTES: f64 = 2e6;

fn run_rom_train(stage: &mut Stage) -> Result<()> {
    let scenario = example("cheek-thread.json")?;
    let (rom, work) = (
        stage.work.join("cheek-thread.ftr"),
        stage.work.join("train"),
    );
    let train = stage.facetwin(
        "train",
        &argv![
            "rom",
            "train",
            &scenario,
            "--held-out",
            "19",
            "--budget",
            "26",
            "--out",
            &rom,
            "--work",
            &work,
            "--json",
        ],
    )?;
    let t = &train.json;
    stage.figure(Figure::against(
        "held-out max error over every skin node (19 states)",
        "mm",
        number(t, "/max_error_mm"),
        "target",
        Some(ROM_ERROR_TARGET_MM),
    ));
    stage.figure(Figure::against(
        "training states",
        "1",
        count(t, "/training_points"),
        "target",
        Some(TRAINING_SOLVES_TARGET),
    ));
    stage.figure(Figure::against(
        "training, wall (26-state sweep, derivatives, held-out check)",
        "s",
        Some(train.measured.wall_seconds),
        "target",
        Some(TRAINING_SECONDS_TARGET),
    ));
    stage.figure(Figure::against(
        "file size",
        "bytes",
        number(t, "/file_size_bytes"),
        "target",
        Some(ROM_SIZE_TARGET_BYTES),
    ));
    let validate = stage.facetwin(
        "validate",
        &argv![
            "rom",
            "validate",
            &rom,
            &scenario,
            "--samples",
            "19",
            "--seed",
            "2",
            "--json",
        ],
    )?;
    stage.figure(Figure::against(
        "max error on 19 fresh random forces (seed 2) against their FE solves",
        "mm",
        number(&validate.json, "/max_error_mm"),
        "target",
        Some(ROM_ERROR_TARGET_MM),
    ));
    stage.details.insert("train".into(), train.json);
    stage.details.insert("validate".into(), validate.json);
    Ok(())
}
