//! Long work in the background: a queue of jobs run one at a time on a worker thread (the heavy
//! solvers already use every core), each with its state in `CASE/jobs/ID/job.json` so that a page
//! reload or a server restart finds it again. A job's results are written to `out.partial/` and
//! renamed to `out/` when complete, and only then is the job marked done: a killed server leaves a
//! finished result whole or no result.
//!
//! The runner is generic over [`JobSpec`]: a kind is a variant with its `run`. Progress goes to a
//! [`JobContext`]; a cancel request takes effect at the next progress report (the solvers report
//! at every Newton iteration), where the job unwinds with [`Cancelled`] and is marked cancelled.

use std::collections::{BTreeMap, HashMap};
use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::time::{SystemTime, UNIX_EPOCH};

use serde::{Deserialize, Serialize};
use tokio::sync::watch;

use super::kinds;
use super::security::random_suffix;
use crate::files::write_atomically;
use crate::register::fit::FitMethod;
use crate::{Error, Result};

/// What to run. The JSON of `POST /api/jobs`, e.g.
/// `{"kind": "solve", "case": "patient-01", "scenario": "scenario.json", "set": {"thread1.force": 2}}`.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum JobSpec {
    /// Solves a scenario of the case (paths relative to the case folder); writes
    /// `stats.json`, `displacements.csv` (mm) and `result.vtu`.
    Solve {
        case: String,
        scenario: String,
        /// Inputs by dotted name (`thread1.force`, N).
        #[serde(default)]
        set: BTreeMap<String, f64>,
    },
    /// Trains a ROM over a scenario of the case (as `facetwin rom train`); writes `rom.ftr` and
    /// `training.json`. The finished solves stay in `CASE/training/KEY/` (KEY: a hash of the
    /// scenario, its model and the inputs), so a cancelled or interrupted training started again
    /// resumes where it was.
    Train {
        case: String,
        scenario: String,
        /// The inputs and their trained ranges by dotted name, e.g. `{"thread1.force": [0, 5]}`
        /// (N); the scenario's `rom.inputs` when empty.
        #[serde(default)]
        inputs: BTreeMap<String, [f64; 2]>,
        /// Other scenario numbers fixed for the whole training.
        #[serde(default)]
        set: BTreeMap<String, f64>,
        /// Largest held-out error over every skin node, mm (scenario's `rom.tolerance`, else 0.01).
        #[serde(default)]
        tolerance: Option<f64>,
        /// Most full solves (scenario's `rom.budget`, else 40 per input).
        #[serde(default)]
        budget: Option<usize>,
        /// Held-out validation solves.
        #[serde(default)]
        held_out: Option<usize>,
    },
    /// Fits a face model of the case to the patient's skin scan or CT; writes `fitted.json`
    /// and `fit_report.json`.
    Fit {
        case: String,
        model: String,
        #[serde(default)]
        skin: Option<String>,
        #[serde(default)]
        ct: Option<String>,
        #[serde(default)]
        landmarks: Option<String>,
        /// `"surface"` (default) or `"image"` (with a CT: the model's reference volume registered
        /// to it, as `facetwin model fit --method image`).
        #[serde(default)]
        method: FitMethod,
    },
}

impl JobSpec {
    pub fn case(&self) -> &str {
        match self {
            JobSpec::Solve { case, .. }
            | JobSpec::Train { case, .. }
            | JobSpec::Fit { case, .. } => case,
        }
    }

    pub fn kind(&self) -> &'static str {
        match self {
            JobSpec::Solve { .. } => "solve",
            JobSpec::Train { .. } => "train",
            JobSpec::Fit { .. } => "fit",
        }
    }

    /// Runs the job, writing its results into `out` (a fresh folder); returns its summary.
    fn run(
        &self,
        case_dir: &Path,
        out: &Path,
        context: &Arc<JobContext>,
    ) -> Result<serde_json::Value> {
        match self {
            JobSpec::Solve { scenario, set, .. } => {
                kinds::solve(case_dir, scenario, set, out, context)
            }
            JobSpec::Train {
                scenario,
                inputs,
                set,
                tolerance,
                budget,
                held_out,
                ..
            } => kinds::train(
                case_dir,
                &kinds::TrainRequest {
                    scenario,
                    inputs,
                    set,
                    tolerance: *tolerance,
                    budget: *budget,
                    held_out: *held_out,
                },
                out,
                context,
            ),
            JobSpec::Fit {
                model,
                skin,
                ct,
                landmarks,
                method,
                ..
            } => kinds::fit(
                case_dir,
                kinds::FitInputs {
                    model,
                    skin: skin.as_deref(),
                    ct: ct.as_deref(),
                    landmarks: landmarks.as_deref(),
                    method: *method,
                },
                out,
                context,
            ),
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JobState {
    Queued,
    Running,
    Done,
    Failed,
    Cancelled,
    /// The server stopped while the job was queued or running; start it again.
    Interrupted,
}

impl JobState {
    pub fn is_final(self) -> bool {
        !matches!(self, JobState::Queued | JobState::Running)
    }
}

/// A job as the API shows it and as `job.json` stores it.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct JobStatus {
    pub id: String,
    pub spec: JobSpec,
    pub state: JobState,
    /// 0..1.
    pub progress: f64,
    pub message: String,
    /// Unix time, s.
    pub created: f64,
    pub started: Option<f64>,
    pub finished: Option<f64>,
    /// The job's summary when done (solver statistics, QA figures).
    pub result: Option<serde_json::Value>,
    /// Figures of the running job the page shows (a training's solve count and held-out error).
    #[serde(default)]
    pub details: Option<serde_json::Value>,
    pub error: Option<String>,
    /// The result files, relative to the workspace (for `GET /api/files/...`).
    pub outputs: Vec<String>,
}

/// The unwinding payload of a cancelled job.
pub struct Cancelled;

/// What a running job reports to.
pub struct JobContext {
    cancel: Arc<AtomicBool>,
    status: Arc<watch::Sender<JobStatus>>,
}

impl JobContext {
    /// Reports progress (0..1) with a message; unwinds with [`Cancelled`] if cancel was asked.
    pub fn report(&self, fraction: f64, message: impl Into<String>) {
        if self.cancel.load(Ordering::Relaxed) {
            resume_unwind(Box::new(Cancelled));
        }
        let message = message.into();
        self.status.send_modify(|s| {
            s.progress = fraction.clamp(0.0, 1.0);
            s.message = message;
        });
    }

    /// [`report`](Self::report) with figures for the page.
    pub fn report_details(
        &self,
        fraction: f64,
        message: impl Into<String>,
        details: serde_json::Value,
    ) {
        self.report(fraction, message);
        self.status.send_modify(|s| s.details = Some(details));
    }

    /// A progress callback for the FE solver: the load fraction reached, the Newton residual.
    pub fn solver_progress(self: &Arc<Self>, from: f64, to: f64) -> crate::fem::ProgressFn {
        let context = Arc::clone(self);
        Arc::new(move |p: &crate::fem::Progress| {
            context.report(
                from + (to - from) * p.load_fraction,
                format!(
                    "solving: load {:.0}%, Newton iteration {}, residual {:.1e}",
                    100.0 * p.load_fraction,
                    p.iteration,
                    p.residual
                ),
            );
        })
    }
}

struct Entry {
    status: Arc<watch::Sender<JobStatus>>,
    cancel: Arc<AtomicBool>,
}

/// The jobs of a workspace.
pub struct Jobs {
    workspace: PathBuf,
    entries: Mutex<HashMap<String, Entry>>,
    queue: Mutex<mpsc::Sender<String>>,
}

impl Jobs {
    /// Loads the jobs stored in the workspace (those that were queued or running are marked
    /// interrupted) and starts the worker thread.
    pub fn open(workspace: &Path) -> Result<Arc<Jobs>> {
        let (sender, receiver) = mpsc::channel();
        let jobs = Arc::new(Jobs {
            workspace: workspace.to_path_buf(),
            entries: Mutex::new(HashMap::new()),
            queue: Mutex::new(sender),
        });
        for mut status in stored_jobs(workspace) {
            if !status.state.is_final() {
                status.state = JobState::Interrupted;
                status.error =
                    Some("the server stopped before the job finished; start it again".into());
                jobs.persist(&status)?;
            }
            jobs.insert(status);
        }
        let worker = Arc::clone(&jobs);
        std::thread::Builder::new()
            .name("facetwin-jobs".into())
            .spawn(move || worker.work(receiver))
            .map_err(|e| Error::Invalid(format!("cannot start the job thread: {e}")))?;
        Ok(jobs)
    }

    fn insert(&self, status: JobStatus) -> Arc<watch::Sender<JobStatus>> {
        let id = status.id.clone();
        let sender = Arc::new(watch::Sender::new(status));
        let entry = Entry {
            status: Arc::clone(&sender),
            cancel: Arc::new(AtomicBool::new(false)),
        };
        self.lock().insert(id, entry);
        sender
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, HashMap<String, Entry>> {
        // A panic elsewhere while holding the lock leaves a usable map: recover it.
        self.entries.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Queues a job (its case must exist) and returns its status.
    pub fn submit(&self, spec: JobSpec) -> Result<JobStatus> {
        let case_dir = self.workspace.join(spec.case());
        if !super::security::is_plain_name(spec.case()) || !case_dir.is_dir() {
            return Err(Error::Invalid(format!(
                "no case '{}' in the workspace; create it with POST /api/cases",
                spec.case()
            )));
        }
        let id = format!("{}-{}", unix_millis(), random_suffix(6));
        let status = JobStatus {
            id: id.clone(),
            spec,
            state: JobState::Queued,
            progress: 0.0,
            message: "queued".into(),
            created: unix_seconds(),
            started: None,
            finished: None,
            result: None,
            details: None,
            error: None,
            outputs: Vec::new(),
        };
        std::fs::create_dir_all(self.job_dir(&status))
            .map_err(|e| Error::io(self.job_dir(&status), e))?;
        self.persist(&status)?;
        self.insert(status.clone());
        let queue = self.queue.lock().unwrap_or_else(|e| e.into_inner());
        queue
            .send(id)
            .map_err(|_| Error::Invalid("the job thread has stopped; restart the server".into()))?;
        Ok(status)
    }

    /// All jobs, newest first.
    pub fn list(&self) -> Vec<JobStatus> {
        let mut all: Vec<JobStatus> = self
            .lock()
            .values()
            .map(|e| e.status.borrow().clone())
            .collect();
        all.sort_by(|a, b| b.id.cmp(&a.id));
        all
    }

    pub fn status(&self, id: &str) -> Option<JobStatus> {
        self.lock().get(id).map(|e| e.status.borrow().clone())
    }

    /// A receiver that sees every change of the job's status.
    pub fn watch(&self, id: &str) -> Option<watch::Receiver<JobStatus>> {
        self.lock().get(id).map(|e| e.status.subscribe())
    }

    /// Asks a job to stop; a queued job is cancelled at once, a running one at its next report.
    pub fn cancel(&self, id: &str) -> Option<JobStatus> {
        let entries = self.lock();
        let entry = entries.get(id)?;
        entry.cancel.store(true, Ordering::Relaxed);
        let status = entry.status.borrow().clone();
        Some(status)
    }

    fn job_dir(&self, status: &JobStatus) -> PathBuf {
        self.workspace
            .join(status.spec.case())
            .join("jobs")
            .join(&status.id)
    }

    fn persist(&self, status: &JobStatus) -> Result<()> {
        let text = serde_json::to_string_pretty(status)
            .map_err(|e| Error::Invalid(format!("cannot encode job {}: {e}", status.id)))?;
        write_atomically(&self.job_dir(status).join("job.json"), text.as_bytes())
    }

    /// The worker: runs the queued jobs in turn until the server stops.
    fn work(&self, queue: mpsc::Receiver<String>) {
        for id in queue {
            let Some((status, cancel)) = self
                .lock()
                .get(&id)
                .map(|e| (Arc::clone(&e.status), Arc::clone(&e.cancel)))
            else {
                continue;
            };
            self.run_one(&status, cancel);
        }
    }

    fn run_one(&self, status: &Arc<watch::Sender<JobStatus>>, cancel: Arc<AtomicBool>) {
        let spec = status.borrow().spec.clone();
        if cancel.load(Ordering::Relaxed) {
            self.finish(status, Err(Outcome::Cancelled));
            return;
        }
        status.send_modify(|s| {
            s.state = JobState::Running;
            s.started = Some(unix_seconds());
            s.message = "started".into();
        });
        let _ = self.persist(&status.borrow());
        let dir = self.job_dir(&status.borrow());
        let partial = dir.join("out.partial");
        let context = Arc::new(JobContext {
            cancel,
            status: Arc::clone(status),
        });
        let outcome = catch_unwind(AssertUnwindSafe(|| {
            let _ = std::fs::remove_dir_all(&partial);
            std::fs::create_dir_all(&partial).map_err(|e| Error::io(&partial, e))?;
            let case_dir = self.workspace.join(spec.case());
            spec.run(&case_dir, &partial, &context)
        }));
        let outcome = match outcome {
            Ok(Ok(summary)) => self
                .publish(&dir, &partial)
                .map(|outputs| (summary, outputs)),
            Ok(Err(error)) => Err(Outcome::Failed(error.to_string())),
            Err(payload) if payload.is::<Cancelled>() => Err(Outcome::Cancelled),
            Err(payload) => Err(Outcome::Failed(format!(
                "internal error: {}",
                panic_text(payload.as_ref())
            ))),
        };
        if outcome.is_err() {
            let _ = std::fs::remove_dir_all(&partial);
        }
        self.finish(status, outcome);
    }

    /// Renames the finished `out.partial/` to `out/` and lists its files (workspace-relative).
    fn publish(&self, dir: &Path, partial: &Path) -> std::result::Result<Vec<String>, Outcome> {
        let out = dir.join("out");
        let failed = |e: std::io::Error| Outcome::Failed(format!("{}: {e}", out.display()));
        let _ = std::fs::remove_dir_all(&out);
        std::fs::rename(partial, &out).map_err(failed)?;
        let mut outputs = Vec::new();
        for entry in std::fs::read_dir(&out).map_err(failed)?.flatten() {
            if let Ok(relative) = entry.path().strip_prefix(&self.workspace) {
                outputs.push(relative.to_string_lossy().replace('\\', "/"));
            }
        }
        outputs.sort();
        Ok(outputs)
    }

    fn finish(
        &self,
        status: &watch::Sender<JobStatus>,
        outcome: std::result::Result<(serde_json::Value, Vec<String>), Outcome>,
    ) {
        status.send_modify(|s| {
            s.finished = Some(unix_seconds());
            match outcome {
                Ok((summary, outputs)) => {
                    s.state = JobState::Done;
                    s.progress = 1.0;
                    s.message = "done".into();
                    s.result = Some(summary);
                    s.outputs = outputs;
                }
                Err(Outcome::Cancelled) => {
                    s.state = JobState::Cancelled;
                    s.message = "cancelled".into();
                }
                Err(Outcome::Failed(error)) => {
                    s.state = JobState::Failed;
                    s.message = "failed".into();
                    s.error = Some(error);
                }
            }
        });
        if let Err(error) = self.persist(&status.borrow()) {
            eprintln!("facetwin serve: {error}");
        }
    }
}

enum Outcome {
    Cancelled,
    Failed(String),
}

fn panic_text(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic".into())
}

/// Every `CASE/jobs/ID/job.json` of the workspace that can be read.
fn stored_jobs(workspace: &Path) -> Vec<JobStatus> {
    let mut found = Vec::new();
    let Ok(cases) = std::fs::read_dir(workspace) else {
        return found;
    };
    for case in cases.flatten() {
        let Ok(jobs) = std::fs::read_dir(case.path().join("jobs")) else {
            continue;
        };
        for job in jobs.flatten() {
            let path = job.path().join("job.json");
            match std::fs::read_to_string(&path).map(|t| serde_json::from_str::<JobStatus>(&t)) {
                Ok(Ok(status)) => found.push(status),
                Ok(Err(e)) => eprintln!("facetwin serve: {}: {e}; job skipped", path.display()),
                Err(_) => {}
            }
        }
    }
    found
}

fn unix_seconds() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

fn unix_millis() -> u128 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_millis())
        .unwrap_or(0)
}
