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
    /// Directory of the page (index.html, main.js, style.css). Default: the first `www` found in
    /// the working folder, beside the binary (or in its `../share/facetwin/`) and in the source
    /// checkout the binary was built from (so that `cargo install --path .` serves the page).
    #[arg(long)]
    pub www: Option<PathBuf>,
    /// Directory of the wasm-pack output (facetwin.js, facetwin_bg.wasm). Default: `pkg`, found
    /// as `www` is.
    #[arg(long)]
    pub pkg: Option<PathBuf>,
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
    let www = args.www.clone().map_or_else(|| find_dir("www"), Ok)?;
    let pkg = args.pkg.clone().map_or_else(|| find_dir("pkg"), Ok)?;
    let site = Site::new(&www, &pkg, &args.roms)?;
    server::run(server::Config {
        port: args.port,
        site: Some(site),
        workspace: args.workspace,
        max_upload: args.max_upload_mb.saturating_mul(1 << 20),
        json: args.json,
    })
}

/// Where a default `name` directory may be: the working folder, beside the binary, the binary's
/// `../share/facetwin/`, and the source checkout the binary was built from.
fn candidates(name: &str) -> Vec<PathBuf> {
    let mut dirs = vec![PathBuf::from(name)];
    if let Some(bin) = std::env::current_exe()
        .ok()
        .and_then(|e| e.parent().map(PathBuf::from))
    {
        dirs.push(bin.join(name));
        dirs.push(bin.join("../share/facetwin").join(name));
    }
    dirs.push(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(name));
    dirs
}

/// The first of [`candidates`] that exists, or an error naming where it looked and the command
/// that builds it.
fn find_dir(name: &str) -> Result<PathBuf> {
    let dirs = candidates(name);
    if let Some(found) = dirs.iter().find(|d| d.is_dir()) {
        return Ok(found.clone());
    }
    let looked: Vec<String> = dirs.iter().map(|d| d.display().to_string()).collect();
    let build = match name {
        "pkg" => format!(
            "build it with `wasm-pack build --target web --out-dir pkg` in the source checkout ({}), or run `./build.sh demo` there",
            env!("CARGO_MANIFEST_DIR")
        ),
        _ => format!("it is the source checkout's `{name}/` ({})", env!("CARGO_MANIFEST_DIR")),
    };
    Err(crate::Error::Invalid(format!(
        "no `{name}` directory for the page (looked in {}): {build}; or give --{name} DIR",
        looked.join(", ")
    )))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The source checkout's `www` is found from any working folder, and a missing directory's
    /// error names where it looked and what to run.
    #[test]
    fn the_page_is_found_from_the_checkout_and_a_missing_one_is_named() {
        let www = find_dir("www").unwrap();
        assert!(www.join("index.html").is_file(), "{}", www.display());
        let message = find_dir("no-such-dir").unwrap_err().to_string();
        assert!(message.contains("looked in no-such-dir"), "{message}");
        assert!(message.contains(env!("CARGO_MANIFEST_DIR")), "{message}");
        assert!(message.contains("--no-such-dir DIR"), "{message}");
    }
}
