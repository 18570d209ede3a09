//! The static part of the server: the page (`www/`), the WebAssembly package built by wasm-pack
//! (`pkg/`) and the ROM files named on the command line (under `/rom/NAME`), with the MIME types
//! browsers insist on (`application/wasm` for streaming compilation).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::security::{percent_decode, percent_encode, resolve_under, PathRefusal};
use crate::{Error, Result};

/// The policy sent with every response: nothing but this origin, wasm compilation allowed; only
/// this origin may frame the pages (the planning page shows the consultation page in a frame).
pub const CONTENT_SECURITY_POLICY: &str =
    "default-src 'self'; script-src 'self' 'wasm-unsafe-eval'; \
style-src 'self'; img-src 'self' blob: data:; connect-src 'self'; worker-src 'self'; \
object-src 'none'; base-uri 'none'; form-action 'none'; frame-ancestors 'self'";

/// What the server hands out: the two directories and the ROM files by URL name.
#[derive(Clone, Debug)]
pub struct Site {
    www: PathBuf,
    pkg: PathBuf,
    roms: BTreeMap<String, PathBuf>,
    /// The first ROM named on the command line: the one the printed URL opens.
    first: Option<String>,
}

impl Site {
    /// Checks the directories and collects the ROM files (a directory gives its `.ftr` files).
    pub fn new(www: &Path, pkg: &Path, roms: &[PathBuf]) -> Result<Site> {
        let www = canonical_dir(www, "the page directory (--www)")?;
        let pkg = canonical_dir(pkg, "the WebAssembly package directory (--pkg); build it with `wasm-pack build --target web --out-dir pkg`")?;
        let mut by_name = BTreeMap::new();
        let mut first = None;
        for path in roms {
            for file in rom_files(path)? {
                let name = file
                    .file_name()
                    .and_then(|n| n.to_str())
                    .ok_or_else(|| {
                        Error::Invalid(format!("{}: the file name is not UTF-8", file.display()))
                    })?
                    .to_string();
                first.get_or_insert_with(|| name.clone());
                if let Some(previous) = by_name.insert(name.clone(), file.clone()) {
                    return Err(Error::Invalid(format!(
                        "two ROM files are both called {name}: {} and {}; rename one",
                        previous.display(),
                        file.display()
                    )));
                }
            }
        }
        Ok(Site {
            www,
            pkg,
            roms: by_name,
            first,
        })
    }

    /// The URL names of the ROM files, sorted.
    pub fn rom_names(&self) -> Vec<String> {
        self.roms.keys().cloned().collect()
    }

    /// The page URL, opening the first ROM when there is one.
    pub fn page_url(&self, port: u16) -> String {
        match &self.first {
            Some(name) => format!("http://127.0.0.1:{port}/?rom=rom/{}", percent_encode(name)),
            None => format!("http://127.0.0.1:{port}/"),
        }
    }

    /// The file behind a request path (already split from its query), or why there is none.
    pub fn resolve(&self, url_path: &str) -> std::result::Result<PathBuf, PathRefusal> {
        let relative = url_path.strip_prefix('/').ok_or(PathRefusal::BadEncoding)?;
        if let Some(name) = relative.strip_prefix("rom/") {
            let name = percent_decode(name).ok_or(PathRefusal::BadEncoding)?;
            return self.roms.get(&name).cloned().ok_or(PathRefusal::NotFound);
        }
        let (root, rest) = match relative.strip_prefix("pkg/") {
            Some(rest) => (&self.pkg, rest),
            None if relative.is_empty() => (&self.www, "index.html"),
            None => (&self.www, relative),
        };
        let real = resolve_under(root, rest)?;
        if real.is_file() {
            Ok(real)
        } else {
            Err(PathRefusal::NotFound)
        }
    }
}

/// The Content-Type of a served file, by extension.
pub fn mime_type(path: &Path) -> &'static str {
    let extension = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    match extension.as_deref() {
        Some("html" | "htm") => "text/html; charset=utf-8",
        Some("js" | "mjs") => "text/javascript; charset=utf-8",
        Some("css") => "text/css; charset=utf-8",
        Some("wasm") => "application/wasm",
        Some("json" | "map") => "application/json",
        Some("png") => "image/png",
        Some("jpg" | "jpeg") => "image/jpeg",
        Some("svg") => "image/svg+xml",
        Some("ico") => "image/x-icon",
        Some("txt" | "md" | "ts" | "csv") => "text/plain; charset=utf-8",
        _ => "application/octet-stream",
    }
}

fn canonical_dir(path: &Path, what: &str) -> Result<PathBuf> {
    let real = path.canonicalize().map_err(|e| Error::io(path, e))?;
    if !real.is_dir() {
        return Err(Error::Invalid(format!(
            "{}: is not a directory; {what}",
            path.display()
        )));
    }
    Ok(real)
}

fn rom_files(path: &Path) -> Result<Vec<PathBuf>> {
    let real = path.canonicalize().map_err(|e| Error::io(path, e))?;
    if real.is_file() {
        return Ok(vec![real]);
    }
    let mut files: Vec<PathBuf> = std::fs::read_dir(&real)
        .map_err(|e| Error::io(&real, e))?
        .filter_map(|entry| entry.ok().map(|e| e.path()))
        .filter(|p| p.is_file() && p.extension().is_some_and(|e| e.eq_ignore_ascii_case("ftr")))
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(Error::Invalid(format!(
            "{}: the directory holds no .ftr ROM file",
            path.display()
        )));
    }
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn site_in(dir: &Path) -> Site {
        let www = dir.join("www");
        let pkg = dir.join("pkg");
        std::fs::create_dir_all(&www).unwrap();
        std::fs::create_dir_all(&pkg).unwrap();
        std::fs::write(www.join("index.html"), "<!doctype html>").unwrap();
        std::fs::write(pkg.join("facetwin_bg.wasm"), b"\0asm").unwrap();
        std::fs::write(dir.join("secret.txt"), "no").unwrap();
        std::fs::write(dir.join("face.ftr"), b"FTR").unwrap();
        Site::new(&www, &pkg, &[dir.join("face.ftr")]).unwrap()
    }

    fn temp_dir(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("facetwin-site-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn resolves_the_page_the_package_and_the_roms() {
        let dir = temp_dir("resolve");
        let site = site_in(&dir);
        assert!(site.resolve("/").unwrap().ends_with("www/index.html"));
        assert!(site
            .resolve("/pkg/facetwin_bg.wasm")
            .unwrap()
            .ends_with("pkg/facetwin_bg.wasm"));
        assert!(site.resolve("/rom/face.ftr").unwrap().ends_with("face.ftr"));
        assert_eq!(site.resolve("/rom/other.ftr"), Err(PathRefusal::NotFound));
        assert_eq!(site.resolve("/missing.js"), Err(PathRefusal::NotFound));
        assert_eq!(site.page_url(9), "http://127.0.0.1:9/?rom=rom/face.ftr");
    }

    #[test]
    fn refuses_paths_out_of_the_served_directories() {
        let dir = temp_dir("escape");
        let site = site_in(&dir);
        for path in [
            "/../secret.txt",
            "/%2e%2e/secret.txt",
            "/pkg/../../secret.txt",
            "/pkg/..%2f..%2fsecret.txt",
            "/..\\secret.txt",
            "/rom/../secret.txt",
            "//etc/passwd",
        ] {
            let outcome = site.resolve(path);
            assert!(
                matches!(outcome, Err(PathRefusal::Escapes | PathRefusal::NotFound)),
                "{path} gave {outcome:?}"
            );
        }
        assert_eq!(site.resolve("/%zz"), Err(PathRefusal::BadEncoding));
    }

    #[test]
    fn knows_the_mime_types_browsers_need() {
        assert_eq!(
            mime_type(Path::new("a/facetwin_bg.wasm")),
            "application/wasm"
        );
        assert_eq!(
            mime_type(Path::new("main.JS")),
            "text/javascript; charset=utf-8"
        );
        assert_eq!(mime_type(Path::new("face.ftr")), "application/octet-stream");
    }
}
