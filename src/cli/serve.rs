//! `facetwin serve`: the page, the ROM files and, with `--workspace`, the HTTP API over a folder
//! of patient cases (the server itself is `crate::server`).

use std::path::PathBuf;

use crate::server::{self, site::Site};
use crate::Result;

/// Serve the browser app, ROM files and the planning API on http://127.0.0.1:PORT/ (loopback only).
///
/// The page is at `/`, the WebAssembly package at `/pkg/`, each ROM file at `/rom/FILE_NAME`; the
/// printed URL opens the first ROM (`?rom=`). Build the package first with
/// `wasm-pack build --target web --out-dir pkg`.
///
/// Start-up prints a line `token: TOKEN`: every request under /api/ needs the header
/// `Authorization: Bearer TOKEN`, and only requests with Host 127.0.0.1:PORT or localhost:PORT
/// and no foreign Origin are answered. With --workspace DIR the API offers the cases of DIR:
/// GET/POST /api/cases, PUT /api/cases/CASE/files/NAME (upload), POST /api/cases/CASE/check
/// (a scenario's threads laid in the case's model: each valid, or why not), GET /api/files/PATH,
/// GET /api/volumes/CT, GET /api/slices/CT, GET /api/outline/MODEL (its skin cut by a CT slice),
/// GET/POST /api/jobs (kinds "solve", "train" (a ROM, as `rom train`), "fit"), GET /api/jobs/ID,
/// GET /api/jobs/ID/events (server-sent events), POST /api/jobs/ID/cancel. The planning page is
/// /plan.html. Stop with Ctrl-C; finished job results stay in DIR, a training's finished solves
/// in DIR/CASE/training/ (a training started again resumes from them).
#[derive(clap::Args, Debug)]
pub struct ServeArgs {
    /// TCP port on 127.0.0.1; 0 picks a free one (the URL printed says which).
    #[arg(long, default_value_t = 8080)]
    pub port: u16,
    /// Directory of the page (index.html, main.js, style.css).
    #[arg(long, default_value = "www")]
    pub www: PathBuf,
    /// Directory of the wasm-pack output (facetwin.js, facetwin_bg.wasm).
    #[arg(long, default_value = "pkg")]
    pub pkg: PathBuf,
    /// The folder of patient cases the API works on (created if missing): one sub-folder per
    /// case, job states and results inside it.
    #[arg(long)]
    pub workspace: Option<PathBuf>,
    /// The largest upload accepted (MiB).
    #[arg(long, default_value_t = 1024)]
    pub max_upload_mb: u64,
    /// Print the URL as one JSON object ({"url", "port", "roms", "token", ...}) before the
    /// `token:` line, instead of text.
    #[arg(long)]
    pub json: bool,
    /// ROM files (.ftr), or directories whose .ftr files are all served.
    pub roms: Vec<PathBuf>,
}

/// Runs `facetwin serve` until the process is stopped.
pub fn run(args: ServeArgs) -> Result<()> {
    let site = Site::new(&args.www, &args.pkg, &args.roms)?;
    server::run(server::Config {
        port: args.port,
        site: Some(site),
        workspace: args.workspace,
        max_upload: args.max_upload_mb.saturating_mul(1 << 20),
        json: args.json,
    })
}
