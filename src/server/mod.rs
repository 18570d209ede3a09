//! The local server of `facetwin serve`: the page and, with a workspace, the HTTP API over a
//! folder of patient cases that the planning page (and scripts) drive. axum on a small tokio
//! runtime, bound to 127.0.0.1 only.
//!
//! * [`security`]: the token, the Host/Origin checks, paths that stay in their root.
//! * [`api`]: the routes (table there); [`site`]: the static page, package and ROM files.
//! * [`jobs`]: the background jobs (queue, progress, cancel, state kept in the workspace);
//!   `kinds`: what each kind of job runs; [`uploads`]: type checks of uploads;
//!   [`slices`]: CT planes through a window/level for the planning page; [`placement`]: the
//!   threads of a scenario checked against the case's model before anything runs; [`outline`]:
//!   a model's skin cut by a CT slice's plane.
//!
//! Workspace layout: `CASE/case.json`, the case's uploaded files beside it, and
//! `CASE/jobs/ID/job.json` with the job's results in `CASE/jobs/ID/out/`.

pub mod api;
pub mod jobs;
mod kinds;
pub mod outline;
pub mod placement;
pub mod security;
pub mod site;
pub mod slices;
pub mod surface;
pub mod uploads;

use std::io::Write;
use std::net::{Ipv4Addr, SocketAddr};
use std::path::PathBuf;
use std::sync::Arc;

use crate::{Error, Result};
use api::{AppState, Workspace};
use security::{percent_encode, Guard};
use site::Site;

/// How to run the server.
pub struct Config {
    /// 0 picks a free port.
    pub port: u16,
    pub site: Option<Site>,
    /// The folder of patient cases; `None` serves the page only (the API answers 404).
    pub workspace: Option<PathBuf>,
    /// The largest upload accepted, bytes.
    pub max_upload: u64,
    /// Announce as one JSON line instead of text.
    pub json: bool,
}

/// Binds 127.0.0.1:PORT, prints the URL and the token, and serves until Ctrl-C.
pub fn run(config: Config) -> Result<()> {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(|e| Error::Invalid(format!("cannot start the server's runtime: {e}")))?;
    runtime.block_on(serve(config))
}

async fn serve(config: Config) -> Result<()> {
    let address = SocketAddr::from((Ipv4Addr::LOCALHOST, config.port));
    let listener = tokio::net::TcpListener::bind(address).await.map_err(|e| {
        Error::Invalid(format!(
            "cannot listen on {address}: {e}; choose another port with --port (0 picks a free one)"
        ))
    })?;
    let port = listener
        .local_addr()
        .map_err(|e| Error::Invalid(format!("cannot read the listening address: {e}")))?
        .port();
    let token = security::new_token()?;
    let workspace = match &config.workspace {
        Some(dir) => Some(open_workspace(dir, config.max_upload)?),
        None => None,
    };
    announce(&config, port, &token, workspace.as_ref());
    let state = Arc::new(AppState {
        guard: Guard::new(token, port),
        site: config.site,
        workspace,
    });
    axum::serve(listener, api::router(state))
        .with_graceful_shutdown(async {
            let _ = tokio::signal::ctrl_c().await;
        })
        .await
        .map_err(|e| Error::Invalid(format!("the server stopped: {e}")))
}

fn open_workspace(dir: &std::path::Path, max_upload: u64) -> Result<Workspace> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let root = dir.canonicalize().map_err(|e| Error::io(dir, e))?;
    let jobs = jobs::Jobs::open(&root)?;
    Ok(Workspace {
        root,
        jobs,
        max_upload,
        volumes: Default::default(),
        skins: Default::default(),
        surfaces: Default::default(),
    })
}

/// The announcement scripts read: a line `token: TOKEN`, and the page URL carrying the token in
/// its fragment (never sent over the network, not in logs or Referer headers).
fn announce(config: &Config, port: u16, token: &str, workspace: Option<&Workspace>) {
    let page = config.site.as_ref().map_or_else(
        || format!("http://127.0.0.1:{port}/"),
        |site| site.page_url(port),
    );
    let with_token = format!("{page}#token={}", percent_encode(token));
    let roms = config
        .site
        .as_ref()
        .map(Site::rom_names)
        .unwrap_or_default();
    let root = workspace.map(|w| w.root.display().to_string());
    let plan = format!(
        "http://127.0.0.1:{port}/plan.html#token={}",
        percent_encode(token)
    );
    if config.json {
        println!(
            "{}",
            serde_json::json!({"url": page, "port": port, "roms": roms, "token": token,
                "url_with_token": with_token, "plan_url": root.as_ref().map(|_| &plan),
                "workspace": root})
        );
    } else {
        println!("facetwin: serving the page on {with_token}");
        for name in &roms {
            println!(
                "  ROM: http://127.0.0.1:{port}/?rom=rom/{}",
                percent_encode(name)
            );
        }
        if let Some(root) = &root {
            println!("  workspace: {root} (API under http://127.0.0.1:{port}/api/)");
            println!("  planning page: {plan}");
        }
        println!("  (loopback only; stop with Ctrl-C)");
    }
    println!("token: {token}");
    let _ = std::io::stdout().flush();
}
