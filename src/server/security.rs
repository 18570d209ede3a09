//! What keeps the local server private to the person who started it: a random token, the Host and
//! Origin checks against DNS rebinding and foreign pages, and paths that cannot leave their root.
//!
//! The server listens on 127.0.0.1 only, but any page the browser opens can still send requests
//! there (a foreign site by `fetch`, or a rebinding host name that resolves to 127.0.0.1); the Host
//! check refuses rebinding names, the Origin check refuses foreign pages, and the token (only in the
//! URL printed on the terminal, read by the page from its fragment) refuses everything else.

use std::path::{Component, Path, PathBuf};

use axum::http::{header, HeaderMap, StatusCode};

/// The characters of a token: URL-safe base64's alphabet (64 of them, so `byte % 64` is uniform).
const TOKEN_ALPHABET: &[u8; 64] =
    b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789-_";
/// 32 characters of 6 random bits each: 192 bits.
const TOKEN_LENGTH: usize = 32;

/// A fresh random token from the operating system's generator.
pub fn new_token() -> crate::Result<String> {
    let mut bytes = [0u8; TOKEN_LENGTH];
    getrandom::fill(&mut bytes).map_err(|e| {
        crate::Error::Invalid(format!("cannot draw a random token from the system: {e}"))
    })?;
    Ok(bytes
        .iter()
        .map(|b| TOKEN_ALPHABET[(b % 64) as usize] as char)
        .collect())
}

/// A few random URL-safe characters (job ids).
pub fn random_suffix(length: usize) -> String {
    let mut bytes = vec![0u8; length];
    // A failing system generator leaves zeros: ids stay unique by their time stamp.
    let _ = getrandom::fill(&mut bytes);
    bytes
        .iter()
        .map(|b| TOKEN_ALPHABET[(b % 36 + 26) as usize].to_ascii_lowercase() as char)
        .collect()
}

/// The names this server answers to: the loopback address and `localhost`, with its port.
#[derive(Clone, Debug)]
pub struct Guard {
    pub token: String,
    hosts: [String; 2],
    origins: [String; 2],
}

impl Guard {
    pub fn new(token: String, port: u16) -> Guard {
        let hosts = [format!("127.0.0.1:{port}"), format!("localhost:{port}")];
        let origins = hosts.clone().map(|h| format!("http://{h}"));
        Guard {
            token,
            hosts,
            origins,
        }
    }

    /// Every request: the Host must be this server's, an Origin (when sent) this server's too.
    pub fn check_site(&self, headers: &HeaderMap) -> Result<(), (StatusCode, String)> {
        let host = header_text(headers, header::HOST).unwrap_or_default();
        if !self.hosts.iter().any(|h| h.eq_ignore_ascii_case(host)) {
            return Err((
                StatusCode::MISDIRECTED_REQUEST,
                format!(
                    "Host '{host}' is not this server; open {} instead",
                    self.origins[0]
                ),
            ));
        }
        if let Some(origin) = header_text(headers, header::ORIGIN) {
            if !self.origins.iter().any(|o| o.eq_ignore_ascii_case(origin)) {
                return Err((
                    StatusCode::FORBIDDEN,
                    format!("requests from the page at '{origin}' are not accepted"),
                ));
            }
        }
        Ok(())
    }

    /// Requests under `/api/`: `Authorization: Bearer TOKEN`.
    pub fn check_token(&self, headers: &HeaderMap) -> Result<(), (StatusCode, String)> {
        let given = header_text(headers, header::AUTHORIZATION)
            .and_then(|v| v.strip_prefix("Bearer "))
            .map(str::trim);
        match given {
            Some(token) if constant_time_equal(token.as_bytes(), self.token.as_bytes()) => Ok(()),
            Some(_) => Err((StatusCode::UNAUTHORIZED, "wrong token".into())),
            None => Err((
                StatusCode::UNAUTHORIZED,
                "send 'Authorization: Bearer TOKEN' with the token that `facetwin serve` printed"
                    .into(),
            )),
        }
    }
}

fn header_text(headers: &HeaderMap, name: header::HeaderName) -> Option<&str> {
    headers.get(name).and_then(|v| v.to_str().ok())
}

/// Compares without stopping at the first difference, so the time taken tells nothing.
fn constant_time_equal(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// Why a path was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PathRefusal {
    /// A malformed `%` escape or a name that is not UTF-8.
    BadEncoding,
    /// `..`, an absolute path, a backslash or a NUL: it would leave its root.
    Escapes,
    /// No such file (or a symbolic link out of the root, which is the same to the client).
    NotFound,
}

impl PathRefusal {
    pub fn status(self) -> StatusCode {
        match self {
            PathRefusal::BadEncoding => StatusCode::BAD_REQUEST,
            PathRefusal::Escapes => StatusCode::FORBIDDEN,
            PathRefusal::NotFound => StatusCode::NOT_FOUND,
        }
    }
}

/// The real file under `root` (already canonical) for a percent-encoded relative URL path,
/// however the client encoded it: decoded once, then only plain components are accepted, and the
/// file's canonical path (symbolic links resolved) must still lie under `root`.
pub fn resolve_under(root: &Path, encoded: &str) -> Result<PathBuf, PathRefusal> {
    let decoded = percent_decode(encoded).ok_or(PathRefusal::BadEncoding)?;
    let relative = plain_relative(&decoded).ok_or(PathRefusal::Escapes)?;
    let real = root
        .join(relative)
        .canonicalize()
        .map_err(|_| PathRefusal::NotFound)?;
    if !real.starts_with(root) {
        return Err(PathRefusal::NotFound);
    }
    Ok(real)
}

/// A relative path of normal components only (no `..`, no root, no drive, no backslash, no NUL).
pub fn plain_relative(path: &str) -> Option<PathBuf> {
    if path.contains('\\') || path.contains('\0') || path.starts_with('/') {
        return None;
    }
    let mut clean = PathBuf::new();
    for component in Path::new(path).components() {
        match component {
            Component::Normal(part) => clean.push(part),
            Component::CurDir => {}
            Component::ParentDir | Component::RootDir | Component::Prefix(_) => return None,
        }
    }
    Some(clean)
}

/// A name that is one plain file or folder name: letters, digits, `-`, `_`, `.` (not leading).
pub fn is_plain_name(name: &str) -> bool {
    (1..=100).contains(&name.len())
        && !name.starts_with('.')
        && name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'-' | b'_' | b'.'))
}

/// Decodes `%XX` escapes; `None` for a malformed escape or a result that is not UTF-8.
pub fn percent_decode(text: &str) -> Option<String> {
    let bytes = text.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%' {
            let hex = std::str::from_utf8(bytes.get(i + 1..i + 3)?).ok()?;
            out.push(u8::from_str_radix(hex, 16).ok()?);
            i += 3;
        } else {
            out.push(bytes[i]);
            i += 1;
        }
    }
    String::from_utf8(out).ok()
}

/// `%XX` for everything but unreserved characters.
pub fn percent_encode(text: &str) -> String {
    text.bytes()
        .map(|b| match b {
            b'A'..=b'Z' | b'a'..=b'z' | b'0'..=b'9' | b'-' | b'_' | b'.' | b'~' => {
                (b as char).to_string()
            }
            _ => format!("%{b:02X}"),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_are_long_url_safe_and_different() {
        let a = new_token().unwrap();
        let b = new_token().unwrap();
        assert_eq!(a.len(), TOKEN_LENGTH);
        assert!(a.bytes().all(|c| TOKEN_ALPHABET.contains(&c)));
        assert_ne!(a, b);
    }

    #[test]
    fn host_origin_and_token_are_checked() {
        let guard = Guard::new("secret-token-0123456789".into(), 9000);
        let headers = |pairs: &[(&'static str, &str)]| {
            let mut map = HeaderMap::new();
            for (name, value) in pairs {
                map.insert(*name, value.parse().unwrap());
            }
            map
        };
        assert!(guard
            .check_site(&headers(&[("host", "127.0.0.1:9000")]))
            .is_ok());
        assert!(guard
            .check_site(&headers(&[("host", "localhost:9000")]))
            .is_ok());
        assert!(guard
            .check_site(&headers(&[("host", "evil.example:9000")]))
            .is_err());
        assert!(guard
            .check_site(&headers(&[("host", "127.0.0.1:9001")]))
            .is_err());
        assert!(guard.check_site(&headers(&[])).is_err());
        let foreign = [
            ("host", "127.0.0.1:9000"),
            ("origin", "http://evil.example"),
        ];
        assert!(guard.check_site(&headers(&foreign)).is_err());
        let null = [("host", "127.0.0.1:9000"), ("origin", "null")];
        assert!(guard.check_site(&headers(&null)).is_err());
        let own = [
            ("host", "127.0.0.1:9000"),
            ("origin", "http://127.0.0.1:9000"),
        ];
        assert!(guard.check_site(&headers(&own)).is_ok());
        let bearer = [("authorization", "Bearer secret-token-0123456789")];
        assert!(guard.check_token(&headers(&bearer)).is_ok());
        let wrong = [("authorization", "Bearer secret-token-012345678X")];
        assert!(guard.check_token(&headers(&wrong)).is_err());
        assert!(guard.check_token(&headers(&[])).is_err());
    }

    #[test]
    fn paths_stay_under_their_root() {
        let root = std::env::temp_dir().join(format!("facetwin-paths-{}", std::process::id()));
        std::fs::create_dir_all(root.join("case")).unwrap();
        std::fs::write(root.join("case/a.txt"), "a").unwrap();
        let root = root.canonicalize().unwrap();
        assert!(resolve_under(&root, "case/a.txt").is_ok());
        assert!(resolve_under(&root, "case%2Fa.txt").is_ok());
        for escape in [
            "../x",
            "%2e%2e/x",
            "case/%2E%2E/%2e%2e/x",
            "/etc/passwd",
            "%2Fetc%2Fpasswd",
            "..%5cx",
            "case/a.txt%00",
        ] {
            assert_eq!(
                resolve_under(&root, escape),
                Err(PathRefusal::Escapes),
                "{escape}"
            );
        }
        assert_eq!(resolve_under(&root, "%zz"), Err(PathRefusal::BadEncoding));
        assert_eq!(
            resolve_under(&root, "case/missing"),
            Err(PathRefusal::NotFound)
        );
        assert!(is_plain_name("patient-01"));
        assert!(!is_plain_name(".jobs") && !is_plain_name("a/b") && !is_plain_name(""));
    }
}
