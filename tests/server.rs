#![cfg(not(target_arch = "wasm32"))]
//! The HTTP API of `facetwin serve --workspace` against the real binary on a loopback port: the
//! token, the Host and Origin checks, path escapes however encoded, uploads (size and type),
//! cases, solve jobs with their progress stream, cancel and state kept across a restart, ROM
//! training jobs (progress, the ROM decoded, resumed after a cancel), fit jobs, and the thread
//! placement check.
//!
//! The client is a few lines of HTTP/1.1 over a `TcpStream`, so that the tests can send what a
//! browser or a hostile page would (a foreign Host, an Origin, `..` unnormalized).

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use facetwin::fem::material::MaterialModel;
use facetwin::mesh::face_model::{FaceModel, LayerMaterial, ModelFrame, ModelLandmark, Provenance};
use facetwin::mesh::VolumeMesh;

/// A running `facetwin serve` and what it printed.
struct Server {
    child: Child,
    port: u16,
    token: String,
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("facetwin-server-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Starts the binary on a free port; reads the JSON announcement and the `token:` line.
fn start(workspace: &Path, extra: &[&str]) -> Server {
    let site = workspace.with_extension("site");
    std::fs::create_dir_all(site.join("www")).unwrap();
    std::fs::create_dir_all(site.join("pkg")).unwrap();
    std::fs::write(
        site.join("www/index.html"),
        "<!doctype html><title>t</title>",
    )
    .unwrap();
    std::fs::write(site.join("pkg/facetwin_bg.wasm"), b"\0asm").unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_facetwin"))
        .args(["serve", "--port", "0", "--json", "--workspace"])
        .arg(workspace)
        .arg("--www")
        .arg(site.join("www"))
        .arg("--pkg")
        .arg(site.join("pkg"))
        .args(extra)
        .stdout(Stdio::piped())
        .spawn()
        .expect("facetwin serve starts");
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    let announced: serde_json::Value =
        serde_json::from_str(&lines.next().unwrap().unwrap()).expect("a JSON announcement");
    let token_line = lines.next().unwrap().unwrap();
    let token = token_line
        .strip_prefix("token: ")
        .expect("a line 'token: TOKEN'")
        .to_string();
    assert!(token.len() >= 16, "{token}");
    assert!(token
        .bytes()
        .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_'));
    assert_eq!(announced["token"], token.as_str());
    let port = announced["port"].as_u64().unwrap() as u16;
    Server { child, port, token }
}

struct Reply {
    status: u16,
    headers: String,
    body: Vec<u8>,
}

impl Reply {
    fn json(&self) -> serde_json::Value {
        serde_json::from_slice(&self.body).unwrap_or_else(|e| {
            panic!("{e}: {}", String::from_utf8_lossy(&self.body));
        })
    }
}

impl Server {
    fn host(&self) -> String {
        format!("127.0.0.1:{}", self.port)
    }

    /// A request with the token and the right Host; `extra` adds or replaces headers.
    fn send(&self, method: &str, path: &str, extra: &[(&str, &str)], body: &[u8]) -> Reply {
        let mut headers: BTreeMap<String, String> = BTreeMap::new();
        headers.insert("host".into(), self.host());
        headers.insert("authorization".into(), format!("Bearer {}", self.token));
        for (name, value) in extra {
            if value.is_empty() {
                headers.remove(*name);
            } else {
                headers.insert(name.to_string(), value.to_string());
            }
        }
        let mut stream = self.connect(method, path, &headers, body);
        let mut raw = Vec::new();
        stream.read_to_end(&mut raw).unwrap();
        parse_reply(&raw)
    }

    fn get(&self, path: &str) -> Reply {
        self.send("GET", path, &[], b"")
    }

    fn post_json(&self, path: &str, body: &serde_json::Value) -> Reply {
        let extra = [("content-type", "application/json")];
        self.send("POST", path, &extra, body.to_string().as_bytes())
    }

    fn connect(
        &self,
        method: &str,
        path: &str,
        headers: &BTreeMap<String, String>,
        body: &[u8],
    ) -> TcpStream {
        let mut stream = TcpStream::connect(("127.0.0.1", self.port)).unwrap();
        stream
            .set_read_timeout(Some(Duration::from_secs(120)))
            .unwrap();
        let mut head = format!("{method} {path} HTTP/1.1\r\nconnection: close\r\n");
        for (name, value) in headers {
            head.push_str(&format!("{name}: {value}\r\n"));
        }
        head.push_str(&format!("content-length: {}\r\n\r\n", body.len()));
        stream.write_all(head.as_bytes()).unwrap();
        stream.write_all(body).unwrap();
        stream
    }

    /// The `status` events of a job's stream, until the stream ends; `on_event` sees each one
    /// as it arrives (to cancel from there).
    fn events(
        &self,
        id: &str,
        mut on_event: impl FnMut(&serde_json::Value),
    ) -> Vec<serde_json::Value> {
        let mut headers = BTreeMap::new();
        headers.insert("host".to_string(), self.host());
        headers.insert(
            "authorization".to_string(),
            format!("Bearer {}", self.token),
        );
        let stream = self.connect("GET", &format!("/api/jobs/{id}/events"), &headers, b"");
        let mut reader = BufReader::new(stream);
        let mut head = String::new();
        loop {
            let mut line = String::new();
            reader.read_line(&mut line).unwrap();
            if line.trim().is_empty() {
                break;
            }
            head.push_str(&line);
        }
        assert!(head.starts_with("HTTP/1.1 200"), "{head}");
        assert!(
            head.to_ascii_lowercase().contains("text/event-stream"),
            "{head}"
        );
        let mut text = String::new();
        let mut events = Vec::new();
        // The body is chunked: size line, bytes, CRLF; a 0 chunk ends it.
        loop {
            let mut size = String::new();
            if reader.read_line(&mut size).unwrap() == 0 {
                break;
            }
            let size = usize::from_str_radix(size.trim(), 16).expect("a chunk size");
            if size == 0 {
                break;
            }
            let mut chunk = vec![0u8; size + 2];
            reader.read_exact(&mut chunk).unwrap();
            text.push_str(std::str::from_utf8(&chunk[..size]).unwrap());
            while let Some(end) = text.find("\n\n") {
                let event: String = text.drain(..end + 2).collect();
                let data: String = event
                    .lines()
                    .filter_map(|l| l.strip_prefix("data: ").or_else(|| l.strip_prefix("data:")))
                    .collect();
                if event.lines().any(|l| l == "event: status") {
                    let value: serde_json::Value = serde_json::from_str(&data).unwrap();
                    on_event(&value);
                    events.push(value);
                }
            }
        }
        events
    }

    fn wait_final(&self, id: &str) -> serde_json::Value {
        let deadline = Instant::now() + Duration::from_secs(300);
        loop {
            let status = self.get(&format!("/api/jobs/{id}")).json();
            let state = status["state"].as_str().unwrap().to_string();
            if !["queued", "running"].contains(&state.as_str()) {
                return status;
            }
            assert!(Instant::now() < deadline, "job {id} still {state}");
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

fn parse_reply(raw: &[u8]) -> Reply {
    let split = raw
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .expect("a complete head");
    let headers = String::from_utf8_lossy(&raw[..split]).to_string();
    let status = headers[9..12].parse().unwrap();
    let mut body = raw[split + 4..].to_vec();
    if headers
        .to_ascii_lowercase()
        .contains("transfer-encoding: chunked")
    {
        body = dechunk(&body);
    }
    Reply {
        status,
        headers,
        body,
    }
}

fn dechunk(mut data: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    loop {
        let line_end = data.windows(2).position(|w| w == b"\r\n").unwrap();
        let size =
            usize::from_str_radix(std::str::from_utf8(&data[..line_end]).unwrap().trim(), 16)
                .unwrap();
        if size == 0 {
            return out;
        }
        out.extend_from_slice(&data[line_end + 2..line_end + 2 + size]);
        data = &data[line_end + 4 + size..];
    }
}

/// A layered block standing in for the face: muscle, hypodermis, dermis, skin bottom up,
/// bone below (z = 0), skin on top.
fn block_model(cells: [usize; 3]) -> FaceModel {
    const SIZE: [f64; 3] = [40.0, 40.0, 12.0];
    const LAYERS: [(&str, f64); 4] = [
        ("muscle", 3.0),
        ("hypodermis", 8.0),
        ("dermis", 10.0),
        ("skin", 12.0),
    ];
    let mut mesh = VolumeMesh::block(SIZE, cells);
    for p in &mut mesh.positions {
        p[0] -= SIZE[0] / 2.0;
    }
    let mut layer_sets: BTreeMap<String, Vec<u32>> = BTreeMap::new();
    for (e, element) in mesh.elements.iter().enumerate() {
        let nodes = element.node_slice();
        let z = nodes
            .iter()
            .map(|&n| mesh.positions[n as usize][2])
            .sum::<f64>()
            / nodes.len() as f64;
        let layer = LAYERS.iter().find(|(_, top)| z < *top).unwrap().0;
        layer_sets.entry(layer.into()).or_default().push(e as u32);
    }
    mesh.element_sets.extend(layer_sets);
    let nodes_at = |z: f64| -> Vec<u32> {
        (0..mesh.positions.len() as u32)
            .filter(|&n| mesh.positions[n as usize][2] == z)
            .collect()
    };
    let (bottom, top) = (nodes_at(0.0), nodes_at(SIZE[2]));
    mesh.node_sets.insert("bone_attached".into(), bottom);
    mesh.node_sets.insert("skin_surface".into(), top.clone());
    let soft = |c10: f64| LayerMaterial {
        model: MaterialModel::NeoHookean {
            c10,
            d1: 2.0 / (200.0 * c10),
        },
        density: 1.0e-9,
        citation: "test".into(),
    };
    let materials = [
        ("skin", 0.02),
        ("dermis", 0.01),
        ("hypodermis", 0.002),
        ("muscle", 0.003),
    ]
    .into_iter()
    .map(|(name, c10)| (name.to_string(), soft(c10)))
    .collect();
    // One landmark on the skin over the thread, so that a ROM of the block shows a readout.
    let centre = top
        .iter()
        .copied()
        .min_by(|&a, &b| {
            let off = |n: u32| {
                let p = mesh.positions[n as usize];
                p[0].hypot(p[1] - SIZE[1] / 2.0)
            };
            off(a).total_cmp(&off(b))
        })
        .unwrap();
    let landmarks = BTreeMap::from([(
        "skin_centre".to_string(),
        ModelLandmark {
            node: centre,
            position: mesh.positions[centre as usize],
            source: "the skin node nearest the top's centre".into(),
        },
    )]);
    FaceModel {
        format: "facetwin-face-model".into(),
        version: 1,
        frame: ModelFrame {
            units: "mm".into(),
            x: "subject's left".into(),
            y: "up".into(),
            z: "out of the face".into(),
            origin: "block corner".into(),
        },
        fibres: vec![[0.0; 3]; mesh.element_count()],
        mesh,
        layers: LAYERS.iter().rev().map(|(n, _)| n.to_string()).collect(),
        muscles: Vec::new(),
        landmarks,
        materials,
        provenance: Provenance {
            generator: "test".into(),
            source: "block".into(),
            source_sha256: String::new(),
            parameters: BTreeMap::new(),
            references: Vec::new(),
        },
    }
}

const THREAD: &str = r#"{
    "model": "block.json",
    "threads": [{ "name": "thread1", "first_cone": {"point": [-10, 10, 12]},
                  "toward": {"point": [10, 30, 12]}, "force": 1.0, "cone_spacing": 6, "length": 30 }]
}"#;

/// Creates a case holding a block model and the thread scenario, uploaded through the API.
fn case_with_block(server: &Server, name: &str, cells: [usize; 3]) {
    let created = server.post_json("/api/cases", &serde_json::json!({ "name": name }));
    assert_eq!(
        created.status,
        201,
        "{}",
        String::from_utf8_lossy(&created.body)
    );
    let model = block_model(cells).to_json().unwrap();
    for (file, bytes) in [
        ("block.json", model.as_bytes()),
        ("scenario.json", THREAD.as_bytes()),
    ] {
        let path = format!("/api/cases/{name}/files/{file}");
        let reply = server.send("PUT", &path, &[], bytes);
        assert_eq!(
            reply.status,
            201,
            "{}",
            String::from_utf8_lossy(&reply.body)
        );
    }
}

#[test]
fn every_api_request_needs_the_token_the_right_host_and_no_foreign_origin() {
    let workspace = temp_dir("guard");
    let server = start(&workspace, &[]);
    assert_eq!(server.get("/api/cases").status, 200);
    assert_eq!(
        server
            .send("GET", "/api/cases", &[("authorization", "")], b"")
            .status,
        401
    );
    let wrong = [("authorization", "Bearer not-the-token-at-all-0000")];
    assert_eq!(server.send("GET", "/api/cases", &wrong, b"").status, 401);
    let body = serde_json::json!({"name": "x"}).to_string();
    let no_token = [("authorization", ""), ("content-type", "application/json")];
    assert_eq!(
        server
            .send("POST", "/api/cases", &no_token, body.as_bytes())
            .status,
        401
    );
    assert!(!workspace.join("x").exists());
    // DNS rebinding: a name that resolves to 127.0.0.1 but is not this server.
    let rebound = format!("attacker.example:{}", server.port);
    for host in [rebound.as_str(), "127.0.0.1", "127.0.0.1:1"] {
        let reply = server.send("GET", "/api/cases", &[("host", host)], b"");
        assert!(
            (400..500).contains(&reply.status),
            "Host {host}: {}",
            reply.status
        );
        // The page too: a rebinding page must not even load.
        let page = server.send("GET", "/", &[("host", host)], b"");
        assert!(
            (400..500).contains(&page.status),
            "Host {host}: {}",
            page.status
        );
    }
    let localhost = format!("localhost:{}", server.port);
    assert_eq!(
        server
            .send("GET", "/api/cases", &[("host", &localhost)], b"")
            .status,
        200
    );
    for origin in ["http://attacker.example", "null", "http://127.0.0.1:1"] {
        let reply = server.send("GET", "/api/cases", &[("origin", origin)], b"");
        assert_eq!(reply.status, 403, "Origin {origin}");
    }
    let own = format!("http://127.0.0.1:{}", server.port);
    assert_eq!(
        server
            .send("GET", "/api/cases", &[("origin", &own)], b"")
            .status,
        200
    );
    // The page itself needs no token, and carries the security headers.
    let page = server.send("GET", "/", &[("authorization", "")], b"");
    assert_eq!(page.status, 200);
    assert!(page
        .headers
        .to_ascii_lowercase()
        .contains("content-security-policy: default-src 'self'"));
    // The package with the MIME type streaming compilation needs.
    let wasm = server.send(
        "GET",
        "/pkg/facetwin_bg.wasm",
        &[("authorization", "")],
        b"",
    );
    assert_eq!(wasm.status, 200);
    assert!(wasm
        .headers
        .to_ascii_lowercase()
        .contains("content-type: application/wasm"));
    assert_eq!(wasm.body, b"\0asm");
    assert_eq!(server.send("POST", "/index.html", &[], b"").status, 405);
}

#[test]
fn cases_are_created_listed_and_filled_with_checked_uploads() {
    let workspace = temp_dir("cases");
    let server = start(&workspace, &["--max-upload-mb", "1"]);
    assert_eq!(server.get("/api/cases").json(), serde_json::json!([]));
    let created = server.post_json("/api/cases", &serde_json::json!({"name": "patient-01"}));
    assert_eq!(created.status, 201);
    assert_eq!(created.json()["name"], "patient-01");
    assert!(workspace.join("patient-01/case.json").is_file());
    let again = server.post_json("/api/cases", &serde_json::json!({"name": "patient-01"}));
    assert_eq!(again.status, 409);
    for bad in ["../evil", ".hidden", "a/b", ""] {
        let reply = server.post_json("/api/cases", &serde_json::json!({"name": bad}));
        assert_eq!(reply.status, 400, "{bad}");
    }
    let upload = server.send(
        "PUT",
        "/api/cases/patient-01/files/skin.obj",
        &[],
        b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
    );
    assert_eq!(
        upload.status,
        201,
        "{}",
        String::from_utf8_lossy(&upload.body)
    );
    let elf = server.send(
        "PUT",
        "/api/cases/patient-01/files/skin2.obj",
        &[],
        b"\x7fELF\x02\x01\x01\0\0\0",
    );
    assert_eq!(elf.status, 415);
    let exe = server.send(
        "PUT",
        "/api/cases/patient-01/files/run.sh",
        &[],
        b"#!/bin/sh\n",
    );
    assert_eq!(exe.status, 415);
    let big = vec![b'v'; (1 << 20) + 10];
    let too_big = server.send("PUT", "/api/cases/patient-01/files/big.obj", &[], &big);
    assert_eq!(too_big.status, 413);
    let escape = server.send(
        "PUT",
        "/api/cases/patient-01/files/..%2F..%2Fevil.obj",
        &[],
        b"v 0 0 0\n",
    );
    assert!((400..500).contains(&escape.status), "{}", escape.status);
    assert!(!workspace.parent().unwrap().join("evil.obj").exists());
    let cases = server.get("/api/cases").json();
    assert_eq!(cases.as_array().unwrap().len(), 1);
    let files: Vec<&str> = cases[0]["files"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["name"].as_str().unwrap())
        .collect();
    assert_eq!(files, ["skin.obj"], "refused uploads leave nothing behind");
    let served = server.get("/api/files/patient-01/skin.obj");
    assert_eq!(served.status, 200);
    assert!(served.body.starts_with(b"v 0 0 0"));
}

#[test]
fn no_path_leaves_the_workspace_however_encoded() {
    let root = temp_dir("escape");
    let workspace = root.join("workspace");
    std::fs::create_dir_all(workspace.join("case")).unwrap();
    std::fs::write(root.join("secret.txt"), "private").unwrap();
    std::fs::write(workspace.join("case/ok.txt"), "fine").unwrap();
    #[cfg(unix)]
    std::os::unix::fs::symlink(root.join("secret.txt"), workspace.join("case/link.txt")).unwrap();
    let server = start(&workspace, &[]);
    assert_eq!(server.get("/api/files/case/ok.txt").status, 200);
    for path in [
        "/api/files/../secret.txt",
        "/api/files/case/../../secret.txt",
        "/api/files/%2e%2e/secret.txt",
        "/api/files/%2E%2E%2Fsecret.txt",
        "/api/files/case%2f..%2f..%2fsecret.txt",
        "/api/files/..%5csecret.txt",
        "/api/files//etc/passwd",
        "/api/files/%2Fetc%2Fpasswd",
        "/api/files/case/link.txt",
        "/api/files/%252e%252e/secret.txt",
        "/api/files/case/ok.txt%00",
        "/../secret.txt",
        "/%2e%2e/secret.txt",
    ] {
        let reply = server.get(path);
        assert!(
            (400..500).contains(&reply.status),
            "{path}: {}",
            reply.status
        );
        assert!(
            !String::from_utf8_lossy(&reply.body).contains("private"),
            "{path}"
        );
    }
}

#[test]
fn a_solve_job_streams_progress_writes_its_results_and_survives_a_restart() {
    let workspace = temp_dir("solve");
    let server = start(&workspace, &[]);
    case_with_block(&server, "p1", [8, 8, 6]);
    let job = serde_json::json!({"kind": "solve", "case": "p1", "scenario": "scenario.json",
                                 "set": {"thread1.force": 2.0}});
    let started = server.post_json("/api/jobs", &job);
    assert_eq!(
        started.status,
        202,
        "{}",
        String::from_utf8_lossy(&started.body)
    );
    let id = started.json()["id"].as_str().unwrap().to_string();
    let events = server.events(&id, |_| {});
    let last = events.last().expect("events");
    assert_eq!(last["state"], "done", "{last}");
    assert!(
        events
            .iter()
            .any(|e| e["state"] == "running"
                && e["message"].as_str().unwrap().starts_with("solving")),
        "solver progress streamed: {events:?}"
    );
    let fractions: Vec<f64> = events
        .iter()
        .map(|e| e["progress"].as_f64().unwrap())
        .collect();
    assert!(
        fractions.windows(2).all(|w| w[1] >= w[0] - 0.5),
        "{fractions:?}"
    );
    // Measured 3.6 mm.
    assert!(
        last["result"]["max_displacement_mm"].as_f64().unwrap() > 1.0,
        "{last}"
    );
    let outputs: Vec<String> = last["outputs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|o| o.as_str().unwrap().to_string())
        .collect();
    let csv = outputs
        .iter()
        .find(|o| o.ends_with("displacements.csv"))
        .expect("a CSV");
    let served = server.get(&format!("/api/files/{csv}"));
    assert_eq!(served.status, 200);
    assert!(served.body.starts_with(b"node,ux,uy,uz\n"));
    assert_eq!(
        served.body.iter().filter(|&&b| b == b'\n').count(),
        1 + 9 * 9 * 7,
        "one line per model node"
    );
    assert!(!workspace.join(format!("p1/jobs/{id}/out.partial")).exists());
    // A bad job is refused with the reason.
    let unknown = server.post_json(
        "/api/jobs",
        &serde_json::json!({"kind": "solve", "case": "nope", "scenario": "s.json"}),
    );
    assert_eq!(unknown.status, 400);
    let failing = server.post_json(
        "/api/jobs",
        &serde_json::json!({"kind": "solve", "case": "p1", "scenario": "missing.json"}),
    );
    let failed = server.wait_final(failing.json()["id"].as_str().unwrap());
    assert_eq!(failed["state"], "failed");
    assert!(
        failed["error"].as_str().unwrap().contains("missing.json"),
        "{failed}"
    );
    // A new server on the same workspace knows the finished job and its results.
    drop(server);
    let again = start(&workspace, &[]);
    let status = again.get(&format!("/api/jobs/{id}")).json();
    assert_eq!(status["state"], "done");
    assert_eq!(status["outputs"], last["outputs"]);
    assert_eq!(again.get(&format!("/api/files/{csv}")).status, 200);
    assert_eq!(again.get("/api/jobs").json().as_array().unwrap().len(), 2);
}

#[test]
fn jobs_are_cancelled_while_running_or_queued() {
    let workspace = temp_dir("cancel");
    let server = start(&workspace, &[]);
    // Fine enough that the solve is still running when the cancel arrives.
    case_with_block(&server, "p1", [24, 24, 12]);
    let job = serde_json::json!({"kind": "solve", "case": "p1", "scenario": "scenario.json"});
    let running = server.post_json("/api/jobs", &job).json()["id"]
        .as_str()
        .unwrap()
        .to_string();
    let queued = server.post_json("/api/jobs", &job).json()["id"]
        .as_str()
        .unwrap()
        .to_string();
    let cancel_queued = server.post_json(
        &format!("/api/jobs/{queued}/cancel"),
        &serde_json::json!({}),
    );
    assert_eq!(cancel_queued.status, 202);
    let mut asked = false;
    let events = server.events(&running, |event| {
        let solving = event["message"].as_str().unwrap().starts_with("solving");
        if solving && !asked {
            asked = true;
            let reply = server.post_json(
                &format!("/api/jobs/{running}/cancel"),
                &serde_json::json!({}),
            );
            assert_eq!(reply.status, 202);
        }
    });
    assert!(asked, "the solver reported progress: {events:?}");
    let last = events.last().unwrap();
    assert_eq!(last["state"], "cancelled", "{last}");
    assert!(last["outputs"].as_array().unwrap().is_empty());
    assert!(!workspace.join(format!("p1/jobs/{running}/out")).exists());
    assert_eq!(server.wait_final(&queued)["state"], "cancelled");
    let stored: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(workspace.join(format!("p1/jobs/{running}/job.json"))).unwrap(),
    )
    .unwrap();
    assert_eq!(stored["state"], "cancelled");
    assert_eq!(
        server
            .post_json("/api/jobs/nope/cancel", &serde_json::json!({}))
            .status,
        404
    );
}

#[test]
fn ct_slices_come_windowed_from_an_uploaded_volume() {
    use facetwin::mesh::{ImageVolume, VoxelData};
    let workspace = temp_dir("slices");
    let server = start(&workspace, &[]);
    let created = server.post_json("/api/cases", &serde_json::json!({"name": "ct"}));
    assert_eq!(created.status, 201);
    // 4 x 3 x 2 voxels of 2 mm; value = 100 i + 10 j + k (HU).
    let mut values = Vec::new();
    for k in 0..2i16 {
        for j in 0..3i16 {
            for i in 0..4i16 {
                values.push(100 * i + 10 * j + k);
            }
        }
    }
    let affine = ImageVolume::axis_aligned_affine([2.0; 3], [0.0; 3]);
    let volume = ImageVolume::new([4, 3, 2], affine, VoxelData::I16(values)).unwrap();
    let file = workspace.with_extension("nii");
    facetwin::imaging::write_nifti(&file, &volume).unwrap();
    let bytes = std::fs::read(&file).unwrap();
    let upload = server.send("PUT", "/api/cases/ct/files/head.nii", &[], &bytes);
    assert_eq!(
        upload.status,
        201,
        "{}",
        String::from_utf8_lossy(&upload.body)
    );
    let info = server.get("/api/volumes/ct/head.nii").json();
    assert_eq!(info["dims"], serde_json::json!([4, 3, 2]));
    assert_eq!(info["spacing"], serde_json::json!([2.0, 2.0, 2.0]));
    let cut = server.get("/api/slices/ct/head.nii?plane=axial&index=1&window=600&level=300");
    assert_eq!(cut.status, 200);
    let lower = cut.headers.to_ascii_lowercase();
    assert!(
        lower.contains("x-slice-width: 4") && lower.contains("x-slice-height: 3"),
        "{lower}"
    );
    assert_eq!(cut.body.len(), 12);
    // Top-left is i = 0, j = 2 (up), k = 1: 21 HU in the window 0..600 -> 9.
    assert_eq!(cut.body[0], 9);
    // Bottom-right: i = 3, j = 0 -> 301 HU -> 128.
    assert_eq!(cut.body[11], 128);
    let past = server.get("/api/slices/ct/head.nii?plane=axial&index=2");
    assert_eq!(past.status, 400);
    assert!(String::from_utf8_lossy(&past.body).contains("past the volume"));
    assert_eq!(
        server
            .get("/api/slices/ct/head.nii?plane=oblique&index=0")
            .status,
        400
    );
    let escape = server.get("/api/slices/ct/%2e%2e/%2e%2e/x.nii?plane=axial&index=0");
    assert!((400..500).contains(&escape.status));
    let no_token = server.send(
        "GET",
        "/api/slices/ct/head.nii?plane=axial&index=0",
        &[("authorization", "")],
        b"",
    );
    assert_eq!(no_token.status, 401);
}

/// The planning page's end-to-end test (`tests/e2e/plan.mjs`) solves a thread over this block;
/// the committed copy must be what `block_model` makes (`FACETWIN_UPDATE_FIXTURES=1` rewrites it).
#[test]
fn the_planning_e2e_block_model_is_current() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/server/block.json");
    let current = block_model([6, 6, 6]).to_json().unwrap();
    if std::env::var_os("FACETWIN_UPDATE_FIXTURES").is_some() {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(&path, &current).unwrap();
    }
    let committed = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        committed == current,
        "{} is out of date: run FACETWIN_UPDATE_FIXTURES=1 cargo test --test server",
        path.display()
    );
}

/// The job's final status, with its stream's events.
fn run_job(
    server: &Server,
    job: &serde_json::Value,
) -> (serde_json::Value, Vec<serde_json::Value>) {
    let started = server.post_json("/api/jobs", job);
    assert_eq!(
        started.status,
        202,
        "{}",
        String::from_utf8_lossy(&started.body)
    );
    let id = started.json()["id"].as_str().unwrap().to_string();
    let events = server.events(&id, |_| {});
    (events.last().expect("events").clone(), events)
}

fn output<'a>(status: &'a serde_json::Value, name: &str) -> &'a str {
    status["outputs"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|o| o.as_str())
        .find(|o| o.ends_with(name))
        .unwrap_or_else(|| panic!("no {name} in {status}"))
}

#[test]
fn a_train_job_streams_solves_and_error_and_writes_a_rom_that_decodes() {
    let workspace = temp_dir("train");
    let server = start(&workspace, &[]);
    case_with_block(&server, "p1", [8, 8, 6]);
    let job = serde_json::json!({"kind": "train", "case": "p1", "scenario": "scenario.json",
        "inputs": {"thread1.force": [0.0, 2.0]}, "tolerance": 0.001, "budget": 8, "held_out": 2});
    let (last, events) = run_job(&server, &job);
    assert_eq!(last["state"], "done", "{last}");
    // Progress: the solve count and, after the first greedy step, the held-out error.
    let messages: Vec<&str> = events
        .iter()
        .filter_map(|e| e["message"].as_str())
        .collect();
    assert!(
        messages
            .iter()
            .any(|m| m.starts_with("solve 1 of at most 8")),
        "{messages:?}"
    );
    assert!(
        messages
            .iter()
            .any(|m| m.contains("Newton iteration") && m.starts_with("solve ")),
        "solver progress inside a solve: {messages:?}"
    );
    let with_error = events
        .iter()
        .find(|e| e["details"]["max_error_mm"].is_number())
        .expect("the held-out error is streamed");
    assert!(with_error["details"]["solves"].as_u64().unwrap() >= 5);
    assert!(messages.iter().any(|m| m.contains("held-out max error")));
    // The ROM: in the job's results, atomically published, decodes, over the block's 81 skin nodes.
    let rom_path = output(&last, "rom.ftr");
    assert!(rom_path.starts_with("p1/jobs/"), "{rom_path}");
    let served = server.get(&format!("/api/files/{rom_path}"));
    assert_eq!(served.status, 200);
    let rom = facetwin::rom::format::decode(&served.body).expect("a valid ROM file");
    assert_eq!(rom.vertex_count(), 9 * 9);
    assert_eq!(rom.header.inputs.len(), 1);
    assert_eq!(rom.header.inputs[0].name, "thread1.force");
    assert_eq!(
        (rom.header.inputs[0].min, rom.header.inputs[0].max),
        (0.0, 2.0)
    );
    let result = &last["result"];
    let v = &rom.header.validation;
    assert_eq!(result["max_error_mm"].as_f64().unwrap(), v.max_error_mm);
    assert!(v.held_out_samples == 2 && v.training_solves >= 5, "{v:?}");
    assert!(result["solves_now"].as_u64().unwrap() >= 5, "{result}");
    assert_eq!(
        std::fs::read(workspace.join(rom_path)).unwrap(),
        served.body,
        "the file on disk is the one served"
    );
    rom_texture_gives_the_trained_rom_the_scan_uvs(&workspace.join(rom_path), &rom, &workspace);
    // The same training again takes every solve from the work directory.
    let (again, _) = run_job(&server, &job);
    assert_eq!(again["state"], "done", "{again}");
    assert_eq!(again["result"]["solves_now"], 0, "{again}");
    assert_eq!(
        again["result"]["progress"]["reused"],
        result["solves_total"]
    );
    assert_eq!(again["result"]["max_error_mm"], result["max_error_mm"]);
    // A moved thread is a new training: nothing reused.
    let moved = THREAD.replace("[-10, 10, 12]", "[-12, 8, 12]");
    let upload = server.send(
        "PUT",
        "/api/cases/p1/files/moved.json",
        &[],
        moved.as_bytes(),
    );
    assert_eq!(upload.status, 201);
    let mut moved_job = job.clone();
    moved_job["scenario"] = "moved.json".into();
    let (other, _) = run_job(&server, &moved_job);
    assert_eq!(other["state"], "done", "{other}");
    assert_eq!(other["result"]["progress"]["reused"], 0, "{other}");
    assert_ne!(other["result"]["work"], result["work"]);
    // A bad input name fails with the scenario's hint.
    let mut bad = job.clone();
    bad["inputs"] = serde_json::json!({"thread9.force": [0, 1]});
    let (failed, _) = run_job(&server, &bad);
    assert_eq!(failed["state"], "failed");
    assert!(
        failed["error"].as_str().unwrap().contains("thread1.force"),
        "{failed}"
    );
}

/// `facetwin rom texture` on a ROM trained over the block (its skin in patient RAS, the model in
/// its own frame: the axis map is found): every skin vertex takes the UV of its closest point on
/// a textured scan of the block's top 0.5 mm above it (UVs linear in x and y, so exact at any
/// point), v flipped to run down the image, and the JPEG unchanged; a ROM of another model is
/// refused with the reason.
fn rom_texture_gives_the_trained_rom_the_scan_uvs(
    rom_file: &Path,
    rom: &facetwin::rom::RomFile,
    workspace: &Path,
) {
    let dir = workspace.with_extension("texture");
    std::fs::create_dir_all(&dir).unwrap();
    // The scan: 50 x 50 mm around the top (x -25..25, y -5..45) at z = 12.5 mm, 5 x 5 quads,
    // u = (x + 25) / 50, v = (y + 5) / 50 (OBJ's v up the image).
    let mut obj = String::from("mtllib scan.mtl\nusemtl skin\n");
    for j in 0..=5 {
        for i in 0..=5 {
            let (x, y) = (-25.0 + 10.0 * i as f64, -5.0 + 10.0 * j as f64);
            obj += &format!(
                "v {x} {y} 12.5\nvt {} {}\n",
                (x + 25.0) / 50.0,
                (y + 5.0) / 50.0
            );
        }
    }
    for j in 0..5 {
        for i in 0..5 {
            let a = 1 + i + 6 * j;
            let (b, c, d) = (a + 1, a + 7, a + 6);
            obj += &format!("f {a}/{a} {b}/{b} {c}/{c}\nf {a}/{a} {c}/{c} {d}/{d}\n");
        }
    }
    std::fs::write(dir.join("scan.obj"), obj).unwrap();
    std::fs::write(dir.join("scan.mtl"), "newmtl skin\nmap_Kd skin.jpg\n").unwrap();
    // Only the JPEG's signature is checked by the command; the bytes must come through unchanged.
    let jpeg = [
        0xFF, 0xD8, 0xFF, 0xE0, 0, 16, b'J', b'F', b'I', b'F', 0, 7, 0xFF, 0xD9,
    ];
    std::fs::write(dir.join("skin.jpg"), jpeg).unwrap();
    let model_path = workspace.join("p1/block.json");
    let out = dir.join("textured.ftr");
    let run = |model: &Path| {
        Command::new(env!("CARGO_BIN_EXE_facetwin"))
            .args(["rom", "texture"])
            .arg(rom_file)
            .arg("--scan")
            .arg(dir.join("scan.obj"))
            .arg("--model")
            .arg(model)
            .arg("--out")
            .arg(&out)
            .arg("--json")
            .output()
            .unwrap()
    };
    let done = run(&model_path);
    assert!(
        done.status.success(),
        "{}",
        String::from_utf8_lossy(&done.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&done.stdout).unwrap();
    let distance = &report["distance_to_scan_mm"];
    assert!(
        (distance["mean"].as_f64().unwrap() - 0.5).abs() < 1e-6
            && (distance["max"].as_f64().unwrap() - 0.5).abs() < 1e-6,
        "every skin vertex is 0.5 mm under the scan: {report}"
    );
    let textured = facetwin::rom::format::decode(&std::fs::read(&out).unwrap()).unwrap();
    assert_eq!(textured.skin.texture_jpeg.as_deref(), Some(&jpeg[..]));
    assert_eq!(
        textured.skin.positions, rom.skin.positions,
        "the skin is unchanged"
    );
    let model = FaceModel::load(&model_path).unwrap();
    let uvs = textured.skin.uvs.as_ref().expect("UVs");
    assert_eq!(uvs.len(), 81);
    for (v, id) in textured.skin.node_ids.iter().enumerate() {
        let node = model.mesh.node_ids.iter().position(|n| n == id).unwrap();
        let [x, y, _] = model.mesh.positions[node];
        let expected = [(x + 25.0) / 50.0, 1.0 - (y + 5.0) / 50.0];
        // Stored as f32: measured 4.8e-8; 3x.
        for k in 0..2 {
            assert!(
                (f64::from(uvs[v][k]) - expected[k]).abs() < 1.5e-7,
                "vertex {v} (node {id} at x {x}, y {y} mm): uv {:?}, expected {expected:?}",
                uvs[v]
            );
        }
    }
    // The same nodes 2 mm deeper are not the ROM's skin: refused, naming the reason.
    let mut moved = model;
    for p in &mut moved.mesh.positions {
        p[2] -= 2.0;
    }
    let moved_path = dir.join("moved.json");
    std::fs::write(&moved_path, moved.to_json().unwrap()).unwrap();
    let refused = run(&moved_path);
    let message = String::from_utf8_lossy(&refused.stderr);
    assert!(
        !refused.status.success() && message.contains("the ROM's skin is not"),
        "{message}"
    );
}

#[test]
fn a_cancelled_train_job_keeps_its_solves_and_a_rerun_resumes() {
    let workspace = temp_dir("train-cancel");
    let server = start(&workspace, &[]);
    case_with_block(&server, "p1", [16, 16, 8]);
    let job = serde_json::json!({"kind": "train", "case": "p1", "scenario": "scenario.json",
        "inputs": {"thread1.force": [0.0, 2.0]}, "tolerance": 1e-6, "budget": 10, "held_out": 2});
    let id = server.post_json("/api/jobs", &job).json()["id"]
        .as_str()
        .unwrap()
        .to_string();
    let mut asked = false;
    let events = server.events(&id, |event| {
        if !asked && event["details"]["solves"].as_u64() >= Some(3) {
            asked = true;
            let reply = server.post_json(&format!("/api/jobs/{id}/cancel"), &serde_json::json!({}));
            assert_eq!(reply.status, 202);
        }
    });
    assert!(asked, "{events:?}");
    let last = events.last().unwrap();
    assert_eq!(last["state"], "cancelled", "{last}");
    assert!(last["outputs"].as_array().unwrap().is_empty());
    let training = workspace.join("p1/training");
    let work = std::fs::read_dir(&training)
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .path();
    let kept = std::fs::read_dir(work.join("snapshots")).unwrap().count();
    assert!(kept >= 2, "finished solves kept: {kept}");
    let (resumed, _) = run_job(&server, &job);
    assert_eq!(resumed["state"], "done", "{resumed}");
    assert_eq!(resumed["result"]["progress"]["reused"], kept);
    assert_eq!(
        resumed["result"]["solves_now"].as_u64().unwrap() as usize + kept,
        resumed["result"]["solves_total"].as_u64().unwrap() as usize,
        "{resumed}"
    );
}

#[test]
fn thread_placement_is_checked_against_the_case_model_before_anything_runs() {
    let workspace = temp_dir("check");
    let server = start(&workspace, &[]);
    case_with_block(&server, "p1", [8, 8, 6]);
    let check = |text: &str| server.send("POST", "/api/cases/p1/check", &[], text.as_bytes());
    let good = check(THREAD);
    assert_eq!(good.status, 200, "{}", String::from_utf8_lossy(&good.body));
    let good = good.json();
    assert_eq!(good["valid"], true, "{good}");
    assert_eq!(good["threads"][0]["name"], "thread1");
    assert_eq!(good["threads"][0]["valid"], true);
    // A second thread running off the block's side (x > 20 mm): invalid, with its own message;
    // the first stays valid.
    let two = THREAD.replace(
        r#""length": 30 }]"#,
        r#""length": 30 },
           { "name": "thread2", "first_cone": {"point": [15, 10, 12]}, "toward": {"point": [60, 10, 12]}, "length": 60 }]"#,
    );
    let verdict = check(&two).json();
    assert_eq!(verdict["valid"], false, "{verdict}");
    assert_eq!(verdict["threads"][0]["valid"], true, "{verdict}");
    let second = &verdict["threads"][1];
    assert_eq!(second["name"], "thread2");
    assert_eq!(second["valid"], false);
    let why = second["error"].as_str().unwrap();
    assert!(
        why.contains("thread2") && why.contains("hypodermis"),
        "{why}"
    );
    // Not a scenario, or a model the case does not have: refused with the reason.
    let garbage = check("{\"model\": ");
    assert_eq!(garbage.status, 400);
    let missing = check(&THREAD.replace("block.json", "nope.json"));
    assert_eq!(missing.status, 400);
    assert!(String::from_utf8_lossy(&missing.body).contains("nope.json"));
    let escape = check(&THREAD.replace("block.json", "../p1/block.json"));
    assert_eq!(escape.status, 400);
    assert_eq!(
        server
            .send("POST", "/api/cases/nope/check", &[], THREAD.as_bytes())
            .status,
        404
    );
    let no_token = server.send(
        "POST",
        "/api/cases/p1/check",
        &[("authorization", "")],
        THREAD.as_bytes(),
    );
    assert_eq!(no_token.status, 401);
    // A job's scenario may not name a model outside its case either.
    let created = server.post_json("/api/cases", &serde_json::json!({"name": "p2"}));
    assert_eq!(created.status, 201);
    let borrowed = THREAD.replace("block.json", "../p1/block.json");
    let upload = server.send(
        "PUT",
        "/api/cases/p2/files/s.json",
        &[],
        borrowed.as_bytes(),
    );
    assert_eq!(upload.status, 201);
    let (failed, _) = run_job(
        &server,
        &serde_json::json!({"kind": "solve", "case": "p2", "scenario": "s.json"}),
    );
    assert_eq!(failed["state"], "failed");
    assert!(
        failed["error"]
            .as_str()
            .unwrap()
            .contains("not a file of the case"),
        "{failed}"
    );
}

/// A skin scan for the block: its top (z = 12 mm) with a 1.5 mm bump, finer than the model.
fn bumped_skin() -> facetwin::mesh::TriSurface {
    let n = 31;
    let mut positions = Vec::new();
    for j in 0..n {
        for i in 0..n {
            let x = -20.0 + 40.0 * i as f64 / (n - 1) as f64;
            let y = 40.0 * j as f64 / (n - 1) as f64;
            let bump = 1.5 * (-(x * x + (y - 20.0) * (y - 20.0)) / 150.0).exp();
            positions.push([x, y, 12.0 + bump]);
        }
    }
    let mut triangles = Vec::new();
    for j in 0..n - 1 {
        for i in 0..n - 1 {
            let a = (j * n + i) as u32;
            let (b, c, d) = (a + 1, a + n as u32, a + n as u32 + 1);
            triangles.push([a, b, d]);
            triangles.push([a, d, c]);
        }
    }
    facetwin::mesh::TriSurface {
        positions,
        triangles,
        ..Default::default()
    }
}

#[test]
fn a_fit_job_fits_the_case_model_to_an_uploaded_scan() {
    let workspace = temp_dir("fit");
    let server = start(&workspace, &[]);
    case_with_block(&server, "p1", [8, 8, 6]);
    let scan = workspace.with_extension("obj");
    facetwin::imaging::surface_io::write_obj(&scan, &bumped_skin()).unwrap();
    let upload = server.send(
        "PUT",
        "/api/cases/p1/files/scan.obj",
        &[],
        &std::fs::read(&scan).unwrap(),
    );
    assert_eq!(
        upload.status,
        201,
        "{}",
        String::from_utf8_lossy(&upload.body)
    );
    let job =
        serde_json::json!({"kind": "fit", "case": "p1", "model": "block.json", "skin": "scan.obj"});
    let (last, events) = run_job(&server, &job);
    assert_eq!(last["state"], "done", "{last}");
    assert!(events
        .iter()
        .any(|e| e["message"].as_str().unwrap().starts_with("fitting")));
    let report = &last["result"];
    let distance = &report["skin_distance_mm"];
    // The skin lands on the scan: measured 2.2e-16 mm; bound a few ulp of the 20 mm
    // coordinates.
    assert!(distance["max"].as_f64().unwrap() < 1e-13, "{report}");
    // Measured 0.993: the bump barely shears the block.
    assert!(
        report["min_scaled_jacobian"].as_f64().unwrap() > 0.95,
        "{report}"
    );
    let fitted_path = output(&last, "fitted.json");
    assert_eq!(server.get(&format!("/api/files/{fitted_path}")).status, 200);
    let model = FaceModel::load(&workspace.join(fitted_path)).unwrap();
    let top = model.mesh.node_set("skin_surface").unwrap();
    let centre = top
        .iter()
        .map(|&n| model.mesh.positions[n as usize])
        .min_by(|a, b| (a[0].hypot(a[1] - 20.0)).total_cmp(&b[0].hypot(b[1] - 20.0)))
        .unwrap();
    // Measured 9.6e-4 mm off; 3x.
    assert!(
        (centre[2] - 13.5).abs() < 3e-3,
        "the skin follows the bump: {centre:?}"
    );
    let stored: serde_json::Value = serde_json::from_slice(
        &server
            .get(&format!("/api/files/{}", output(&last, "fit_report.json")))
            .body,
    )
    .unwrap();
    assert_eq!(stored["skin_distance_mm"], *distance);
    assert_eq!(report["method"], "surface", "{report}");
    // The image-based fit registers the model to a CT: with a surface scan the job fails and
    // says why.
    let image = serde_json::json!({"kind": "fit", "case": "p1", "model": "block.json",
        "skin": "scan.obj", "method": "image"});
    let (last, _) = run_job(&server, &image);
    assert_eq!(last["state"], "failed", "{last}");
    assert!(
        last.to_string().contains("needs the patient's CT"),
        "{last}"
    );
}

#[test]
fn the_model_outline_over_a_ct_slice_is_its_skin_cut_by_the_plane() {
    use facetwin::mesh::{ImageVolume, VoxelData};
    let workspace = temp_dir("outline");
    let server = start(&workspace, &[]);
    case_with_block(&server, "p1", [8, 8, 6]);
    // 2 mm voxels from (-24, -4, -4) mm: world = 2 ijk + origin.
    let dims = [24, 24, 12];
    let affine = ImageVolume::axis_aligned_affine([2.0; 3], [-24.0, -4.0, -4.0]);
    let volume = ImageVolume::new(dims, affine, VoxelData::I16(vec![0; 24 * 24 * 12])).unwrap();
    let file = workspace.with_extension("nii");
    facetwin::imaging::write_nifti(&file, &volume).unwrap();
    let upload = server.send(
        "PUT",
        "/api/cases/p1/files/ct.nii",
        &[],
        &std::fs::read(&file).unwrap(),
    );
    assert_eq!(upload.status, 201);
    // Coronal slice 7 is y = 10 mm: it cuts the block's skin (z = 12 mm, voxel k = 8) along
    // x = -20..20 mm, voxel i = 2..22.
    let cut = server
        .get("/api/outline/p1/block.json?volume=p1/ct.nii&plane=coronal&index=7")
        .json();
    let segments = cut["segments"].as_array().unwrap();
    assert!(!segments.is_empty(), "{cut}");
    let mut across = Vec::new();
    for s in segments {
        let s: Vec<f64> = s
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        assert!(
            (s[1] - 8.0).abs() < 1e-9 && (s[3] - 8.0).abs() < 1e-9,
            "{s:?}"
        );
        across.extend([s[0], s[2]]);
    }
    let (low, high) = across
        .iter()
        .fold((f64::MAX, f64::MIN), |(l, h), &u| (l.min(u), h.max(u)));
    // Measured 0 (here and the length below): bound 10 ulp of 22 mm.
    assert!(
        (low - 2.0).abs() < 4e-14 && (high - 22.0).abs() < 4e-14,
        "{low} {high}"
    );
    let length: f64 = segments
        .iter()
        .map(|s| (s[2].as_f64().unwrap() - s[0].as_f64().unwrap()).abs())
        .sum();
    assert!(
        (length - 20.0).abs() < 4e-14,
        "one line across, no overlaps: {length}"
    );
    // Above the block (axial slice 10, z = 16 mm): nothing.
    let above = server
        .get("/api/outline/p1/block.json?volume=p1/ct.nii&plane=axial&index=10")
        .json();
    assert!(above["segments"].as_array().unwrap().is_empty());
    let past = server.get("/api/outline/p1/block.json?volume=p1/ct.nii&plane=axial&index=12");
    assert_eq!(past.status, 422);
    let escape =
        server.get("/api/outline/p1/block.json?volume=p1/%2e%2e/%2e%2e/x.nii&plane=axial&index=0");
    assert!((400..500).contains(&escape.status));
    let not_a_model = server.get("/api/outline/p1/ct.nii?volume=p1/ct.nii&plane=axial&index=0");
    assert_eq!(not_a_model.status, 422);
}

#[test]
fn the_3d_skin_of_a_model_a_scan_and_a_ct_comes_in_world_mm() {
    use facetwin::mesh::{ImageVolume, VoxelData};
    let workspace = temp_dir("surface");
    let server = start(&workspace, &[]);
    case_with_block(&server, "p1", [8, 8, 6]);
    let coordinates = |reply: &serde_json::Value| -> Vec<[f64; 3]> {
        let flat: Vec<f64> = reply["positions"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        flat.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect()
    };
    // The model: its top face only (the skin_surface nodes), 9 x 9 vertices, 8 x 8 x 2 triangles,
    // with the front and top its frame's words give.
    let model = server.get("/api/surface/p1/block.json");
    assert_eq!(
        model.status,
        200,
        "{}",
        String::from_utf8_lossy(&model.body)
    );
    let model = model.json();
    let points = coordinates(&model);
    assert_eq!((model["vertices"].as_u64(), points.len()), (Some(81), 81));
    assert_eq!(model["triangles"].as_array().unwrap().len(), 3 * 128);
    assert!(
        points.iter().all(|p| p[2] == 12.0),
        "the skin is the top, z = 12 mm"
    );
    let (low, high) = points
        .iter()
        .fold(([f64::MAX; 2], [f64::MIN; 2]), |(l, h), p| {
            (
                [l[0].min(p[0]), l[1].min(p[1])],
                [h[0].max(p[0]), h[1].max(p[1])],
            )
        });
    assert_eq!((low, high), ([-20.0, 0.0], [20.0, 40.0]));
    assert_eq!(model["anterior"], serde_json::json!([0.0, 0.0, 1.0]));
    assert_eq!(model["superior"], serde_json::json!([0.0, 1.0, 0.0]));
    // A scan: as read, no view directions.
    let obj = b"v 0 0 0\nv 10 0 0\nv 10 10 0\nv 0 10 0\nf 1 2 3\nf 1 3 4\n";
    assert_eq!(
        server
            .send("PUT", "/api/cases/p1/files/scan.obj", &[], obj)
            .status,
        201
    );
    let scan = server.get("/api/surface/p1/scan.obj").json();
    assert_eq!(scan["triangles"], serde_json::json!([0, 1, 2, 0, 2, 3]));
    assert!(scan["anterior"].is_null());
    // A CT: a ball of soft tissue (40 HU) of radius 10 mm in air; its skin at -300 HU lies on
    // the ball's surface (within a voxel), in world mm through the affine, and RAS gives the view.
    let dims = [20, 20, 20];
    let affine = ImageVolume::axis_aligned_affine([2.0; 3], [-19.0, 81.0, -19.0]);
    let mut voxels = Vec::with_capacity(8000);
    for k in 0..20 {
        for j in 0..20 {
            for i in 0..20 {
                let r = [i, j, k].map(|c| 2.0 * c as f64 - 19.0);
                let inside = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt() < 10.0;
                voxels.push(if inside { 40i16 } else { -1000 });
            }
        }
    }
    let volume = ImageVolume::new(dims, affine, VoxelData::I16(voxels)).unwrap();
    let file = workspace.with_extension("nii");
    facetwin::imaging::write_nifti(&file, &volume).unwrap();
    let bytes = std::fs::read(&file).unwrap();
    assert_eq!(
        server
            .send("PUT", "/api/cases/p1/files/ct.nii", &[], &bytes)
            .status,
        201
    );
    let ct = server.get("/api/surface/p1/ct.nii");
    assert_eq!(ct.status, 200, "{}", String::from_utf8_lossy(&ct.body));
    let ct = ct.json();
    let points = coordinates(&ct);
    // Measured 1466.
    assert!(points.len() > 1000, "{} vertices", points.len());
    for p in &points {
        let r = (p[0] * p[0] + (p[1] - 100.0).powi(2) + p[2] * p[2]).sqrt();
        assert!(
            (r - 10.0).abs() < 2.0,
            "{p:?} is {r} mm from the ball's centre"
        );
    }
    assert_eq!(ct["anterior"], serde_json::json!([0.0, 1.0, 0.0]));
    // Refusals: no token, a path out of the workspace, a file without a surface.
    let no_token = server.send(
        "GET",
        "/api/surface/p1/block.json",
        &[("authorization", "")],
        b"",
    );
    assert_eq!(no_token.status, 401);
    let escape = server.get("/api/surface/p1/%2e%2e/%2e%2e/etc/passwd");
    assert!((400..500).contains(&escape.status), "{}", escape.status);
    let missing = server.get("/api/surface/p1/no-such-model.json");
    assert_eq!(missing.status, 404);
    let not_a_model = server.get("/api/surface/p1/scenario.json");
    assert_eq!(not_a_model.status, 422);
    let message = String::from_utf8_lossy(&not_a_model.body).into_owned();
    assert!(
        message.contains("scenario.json"),
        "the error names the file: {message}"
    );
}
