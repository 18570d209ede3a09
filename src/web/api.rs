//! The JavaScript face of the app: the `FaceTwin` class that `www/main.js` drives (and that the
//! page's `window.facetwin` API wraps). Structured results cross as JSON strings; errors as
//! `Error` objects whose message is the decoder's or evaluator's own.

use wasm_bindgen::prelude::*;

use crate::web::app::{Model, OverlayOptions};
use crate::web::camera::{OrbitCamera, View};
use crate::web::render::geometry::COLORMAP_STOPS;
use crate::web::render::{BackendChoice, Gpu, Renderer, Scene};

/// Display options the page toggles.
#[derive(Clone, Copy, Debug)]
struct Display {
    colormap: bool,
    /// Weight of the colour map over the texture when both are on.
    colormap_weight: f32,
    texture: bool,
    threads: bool,
    landmarks: bool,
    ghost: bool,
    before: bool,
}

impl Default for Display {
    fn default() -> Self {
        Display {
            colormap: true,
            colormap_weight: 0.85,
            texture: false,
            threads: true,
            landmarks: false,
            ghost: false,
            before: false,
        }
    }
}

/// Decodes the JPEG of a ROM's texture (`FaceTwin::texture_jpeg`) for `FaceTwin::set_texture`.
/// A free function: the app stays free for frames while the browser decodes.
#[wasm_bindgen(js_name = decodeJpeg)]
pub async fn decode_jpeg(bytes: Vec<u8>) -> Result<web_sys::ImageBitmap, JsError> {
    crate::web::render::decode_jpeg(&bytes)
        .await
        .map_err(js_error)
}

/// The app behind the page: one canvas, one ROM at a time.
#[wasm_bindgen]
pub struct FaceTwin {
    gpu: Gpu,
    renderer: Renderer,
    surface_format: Option<wgpu::TextureFormat>,
    size: (u32, u32),
    camera: OrbitCamera,
    model: Option<Model>,
    display: Display,
    has_texture: bool,
    dirty: bool,
    /// Milliseconds of CPU work of the last input change (evaluate, normals, colours, overlay).
    last_compute_ms: f64,
}

fn js_error(message: impl std::fmt::Display) -> JsError {
    JsError::new(&message.to_string())
}

fn now_ms() -> f64 {
    web_sys::window()
        .and_then(|w| w.performance())
        .map_or(0.0, |p| p.now())
}

fn to_json<T: serde::Serialize>(value: &T) -> String {
    serde_json::to_string(value).unwrap_or_else(|_| "null".into())
}

#[wasm_bindgen]
impl FaceTwin {
    /// Opens the GPU on `canvas` with `backend` ("auto", "webgpu" or "webgl2").
    pub async fn create(
        canvas: web_sys::HtmlCanvasElement,
        backend: String,
    ) -> Result<FaceTwin, JsError> {
        console_error_panic_hook::set_once();
        let choice = BackendChoice::parse(&backend).map_err(js_error)?;
        let size = (canvas.width().max(1), canvas.height().max(1));
        let gpu = Gpu::new(choice, Some(canvas)).await.map_err(js_error)?;
        let renderer = Renderer::new(&gpu);
        let mut app = FaceTwin {
            gpu,
            renderer,
            surface_format: None,
            size,
            camera: OrbitCamera::framing(glam::Vec3::splat(-100.0), glam::Vec3::splat(100.0)),
            model: None,
            display: Display::default(),
            has_texture: false,
            dirty: true,
            last_compute_ms: 0.0,
        };
        app.configure_surface();
        Ok(app)
    }

    /// "WebGPU" or "WebGL2".
    pub fn backend(&self) -> String {
        self.gpu.backend_name().into()
    }

    /// Why the GPU device was lost, or `undefined` while it works. A lost device shows nothing
    /// more: the page starts over on a new canvas (WebGL2 when WebGPU was lost).
    pub fn lost(&self) -> Option<String> {
        self.gpu.lost()
    }

    /// Resolves when the device answers (a small buffer mapped), rejects with the reason when it
    /// was lost: the page checks this after its first frames, since some browsers lose a WebGPU
    /// device at the first present of a canvas they cannot composite (headless Chromium with GL
    /// compositing).
    pub async fn check_device(&self) -> Result<(), JsError> {
        let mapped = self.renderer.check_device().await;
        match (self.gpu.lost(), mapped) {
            (Some(reason), _) => Err(js_error(reason)),
            (None, Err(error)) => Err(js_error(format!(
                "the {} device does not answer: {error}",
                self.gpu.backend_name()
            ))),
            (None, Ok(())) => Ok(()),
        }
    }

    /// The adapter's description (vendor, device, driver), for the page's "about" line.
    pub fn adapter(&self) -> String {
        let info = self.gpu.adapter.get_info();
        format!("{} {} {}", info.name, info.driver, info.driver_info)
            .trim()
            .to_string()
    }

    /// Decodes a `.ftr` file and shows it; on error the previous ROM stays and the error says why.
    pub fn load(&mut self, bytes: &[u8]) -> Result<(), JsError> {
        let mut model = Model::load(bytes).map_err(js_error)?;
        // The rest shape, shaded by the model (normals over the skin's own triangles, smooth
        // across texture seams), is the "before" ghost; refresh_geometry reshades the current one.
        model.shade(true);
        let render = model.render_mesh();
        self.renderer
            .set_skin(model.vertices(), &render.triangles, render.uvs.as_deref());
        let (min, max) = bounds(&model.rom().skin.positions);
        self.camera = OrbitCamera::framing(min, max);
        self.has_texture = false;
        self.display.texture = false;
        self.model = Some(model);
        self.refresh_geometry();
        Ok(())
    }

    /// The JPEG of the patient's texture, when the ROM has one (the page decodes it).
    pub fn texture_jpeg(&self) -> Option<Vec<u8>> {
        let model = self.model.as_ref()?;
        model.rom().skin.uvs.as_ref()?;
        model.rom().skin.texture_jpeg.clone()
    }

    /// Uses a decoded image as the patient's texture, and shows it.
    pub fn set_texture(&mut self, bitmap: web_sys::ImageBitmap) {
        self.renderer.set_texture_bitmap(bitmap);
        self.has_texture = true;
        self.display.texture = true;
        self.dirty = true;
    }

    pub fn has_texture(&self) -> bool {
        self.has_texture
    }

    /// The inputs as JSON: `[{name, unit, min, max, default, value}]`.
    pub fn inputs(&self) -> String {
        to_json(&self.model.as_ref().map(Model::inputs).unwrap_or_default())
    }

    /// Sets an input (clamped to its trained range), recomputes; returns the value used.
    pub fn set(&mut self, name: &str, value: f64) -> Result<f64, JsError> {
        let start = now_ms();
        let model = self
            .model
            .as_mut()
            .ok_or_else(|| js_error("no ROM is loaded"))?;
        let used = model.set(name, value).map_err(js_error)?;
        self.refresh_geometry();
        self.last_compute_ms = now_ms() - start;
        Ok(used)
    }

    /// Every input back to its default.
    pub fn reset_inputs(&mut self) -> Result<(), JsError> {
        let model = self
            .model
            .as_mut()
            .ok_or_else(|| js_error("no ROM is loaded"))?;
        let defaults: Vec<f64> = model.inputs().iter().map(|i| i.default).collect();
        model.set_all(&defaults).map_err(js_error)?;
        self.refresh_geometry();
        Ok(())
    }

    /// The displacement of every skin vertex (mm, x y z per vertex) for the current inputs.
    pub fn displacement(&self) -> Vec<f32> {
        self.model
            .as_ref()
            .map(|m| m.displacement().to_vec())
            .unwrap_or_default()
    }

    /// The landmarks as JSON: `[{name, displacement: [x, y, z], magnitude}]`, mm.
    pub fn landmarks(&self) -> String {
        to_json(
            &self
                .model
                .as_ref()
                .map(Model::landmarks)
                .unwrap_or_default(),
        )
    }

    /// What the page shows about the ROM, as JSON: validation, provenance, asymmetry, clamping.
    pub fn summary(&self) -> String {
        let Some(model) = &self.model else {
            return "null".into();
        };
        let header = &model.rom().header;
        let clamped: Vec<_> = model
            .clamped()
            .iter()
            .map(|c| serde_json::json!({"name": c.name, "requested": c.requested, "used": c.used}))
            .collect();
        to_json(&serde_json::json!({
            "vertices": model.rom().vertex_count(),
            "modes": model.rom().mode_count(),
            "tolerance_mm": header.tolerance_mm,
            "validation": {
                "max_error_mm": header.validation.max_error_mm,
                "p95_error_mm": header.validation.p95_error_mm,
                "held_out_samples": header.validation.held_out_samples,
                "training_solves": header.validation.training_solves,
                "stop_reason": header.validation.stop_reason,
                "kind": header.validation.kind,
                "samples": header.validation.samples,
                "seed": header.validation.seed,
                "held_out_max_error_mm": header.validation.held_out_max_error_mm,
            },
            "quantization_bound_mm": header.modes.quantization_bound_mm,
            "provenance": {
                "model": header.provenance.model,
                "scenario": header.provenance.scenario,
                "tool_version": header.provenance.tool_version,
                "created_utc": header.provenance.created_utc,
            },
            "asymmetry": model.asymmetry(),
            "clamped": clamped,
            "full_scale_mm": model.full_scale_mm(),
            "texture": self.has_texture,
            "last_compute_ms": self.last_compute_ms,
        }))
    }

    /// Mean milliseconds of compute per input change over `n` changes (each input swept across
    /// its range in turn): evaluating the ROM, the smooth normals and colours of the displaced
    /// skin and the overlays, i.e. all the CPU work of a slider move before the GPU upload. The
    /// inputs are restored afterwards.
    pub fn time_update(&mut self, n: u32) -> Result<f64, JsError> {
        let overlay = self.overlay_options();
        let before = self.display.before;
        let model = self
            .model
            .as_mut()
            .ok_or_else(|| js_error("no ROM is loaded"))?;
        let mean = sweep_inputs(model, n, |model| {
            model.shade(before);
            std::hint::black_box(model.overlay(overlay));
        })?;
        self.refresh_geometry();
        Ok(mean)
    }

    /// Mean milliseconds of the ROM evaluation alone per input change, swept as
    /// [`FaceTwin::time_update`] sweeps: the same work as the native evaluator's
    /// (`examples/rom_bench.rs`), for a like-for-like comparison of WebAssembly and native code.
    pub fn time_evaluate(&mut self, n: u32) -> Result<f64, JsError> {
        let model = self
            .model
            .as_mut()
            .ok_or_else(|| js_error("no ROM is loaded"))?;
        sweep_inputs(model, n, |_| {})
    }

    /// Milliseconds of compute of the last input change.
    pub fn last_compute_ms(&self) -> f64 {
        self.last_compute_ms
    }

    /// Display switches: "colormap", "texture", "threads", "landmarks", "ghost", "before".
    pub fn set_option(&mut self, name: &str, on: bool) -> Result<(), JsError> {
        let d = &mut self.display;
        match name {
            "colormap" => d.colormap = on,
            "texture" => d.texture = on && self.has_texture,
            "threads" => d.threads = on,
            "landmarks" => d.landmarks = on,
            "ghost" => d.ghost = on,
            "before" => d.before = on,
            other => return Err(js_error(format!("unknown display option {other:?}"))),
        }
        self.refresh_geometry();
        Ok(())
    }

    /// The displacement (mm) at the hot end of the colour map.
    pub fn full_scale_mm(&self) -> f32 {
        self.model.as_ref().map_or(1.0, Model::full_scale_mm)
    }

    pub fn set_full_scale_mm(&mut self, mm: f32) {
        if let Some(model) = self.model.as_mut() {
            model.set_full_scale_mm(mm);
        }
        self.refresh_geometry();
    }

    /// The colour map's stops (sRGB bytes, evenly spaced from 0 to full scale), as JSON.
    pub fn colormap_stops() -> String {
        to_json(&COLORMAP_STOPS)
    }

    /// Turns the camera by a drag of (dx, dy) CSS pixels.
    pub fn orbit(&mut self, dx: f32, dy: f32) {
        self.camera.orbit(dx, dy, self.css_height());
        self.dirty = true;
    }

    pub fn pan(&mut self, dx: f32, dy: f32) {
        self.camera.pan(dx, dy, self.css_height());
        self.dirty = true;
    }

    /// Multiplies the camera distance (< 1 zooms in).
    pub fn zoom(&mut self, factor: f32) {
        self.camera.zoom(factor);
        self.dirty = true;
    }

    /// "front", "left" or "right".
    pub fn reset_view(&mut self, view: &str) -> Result<(), JsError> {
        self.camera.reset(View::parse(view).map_err(js_error)?);
        self.dirty = true;
        Ok(())
    }

    /// The canvas's drawing-buffer size in device pixels.
    pub fn resize(&mut self, width: u32, height: u32) {
        let size = (width.max(1), height.max(1));
        if size != self.size {
            self.size = size;
            self.configure_surface();
        }
    }

    /// Whether something changed since the last frame.
    pub fn needs_redraw(&self) -> bool {
        self.dirty
    }

    /// Draws a frame to the canvas.
    pub fn render(&mut self) -> Result<(), JsError> {
        let (Some(surface), Some(format)) = (&self.gpu.surface, self.surface_format) else {
            return Err(js_error("the canvas has no presentation surface"));
        };
        let frame = match surface.get_current_texture() {
            wgpu::CurrentSurfaceTexture::Success(frame)
            | wgpu::CurrentSurfaceTexture::Suboptimal(frame) => frame,
            // Lost or outdated after a resize: reconfigure and draw on the next frame.
            _ => {
                self.configure_surface();
                return Ok(());
            }
        };
        let view = frame.texture.create_view(&Default::default());
        let scene = self.scene();
        self.renderer.render(&view, format, self.size, &scene);
        self.gpu.queue.present(frame);
        self.dirty = false;
        Ok(())
    }

    /// Draws the current view offscreen at the canvas size and returns RGBA bytes (rows from the
    /// top), for the page's PNG screenshot: canvas read-back of WebGPU is not reliable.
    pub async fn snapshot(&mut self) -> Result<Vec<u8>, JsError> {
        let scene = self.scene();
        let (w, h) = self.size;
        self.renderer
            .render_to_rgba(w, h, &scene)
            .await
            .map_err(js_error)
    }

    pub fn width(&self) -> u32 {
        self.size.0
    }

    pub fn height(&self) -> u32 {
        self.size.1
    }
}

impl FaceTwin {
    fn css_height(&self) -> f32 {
        let ratio = web_sys::window().map_or(1.0, |w| w.device_pixel_ratio()) as f32;
        self.size.1 as f32 / ratio.max(0.5)
    }

    fn overlay_options(&self) -> OverlayOptions {
        OverlayOptions {
            threads: self.display.threads,
            landmarks: self.display.landmarks,
        }
    }

    /// Reshades the skin (after or before) and rebuilds the overlays, then uploads both.
    fn refresh_geometry(&mut self) {
        let options = self.overlay_options();
        let before = self.display.before;
        if let Some(model) = self.model.as_mut() {
            model.shade(before);
            // Errors here mean a vertex-count mismatch, impossible for a mesh set from this model.
            let _ = self.renderer.update_skin(model.vertices());
            let overlay = model.overlay(options);
            self.renderer.update_overlay(overlay);
        }
        self.dirty = true;
    }

    fn scene(&self) -> Scene {
        let aspect = self.size.0 as f32 / self.size.1.max(1) as f32;
        let d = &self.display;
        Scene {
            view_proj: self.camera.view_proj(aspect),
            eye: self.camera.eye(),
            // A head light from the viewer's upper left: follows the camera.
            light_dir: self.camera.direction() + glam::Vec3::Z * 0.5,
            colormap_weight: if d.colormap {
                if d.texture {
                    d.colormap_weight
                } else {
                    1.0
                }
            } else {
                0.0
            },
            use_texture: d.texture && self.has_texture,
            ghost: d.ghost && !d.before,
            overlay: d.threads || d.landmarks,
            ..Scene::default()
        }
    }

    fn configure_surface(&mut self) {
        let Some(surface) = &self.gpu.surface else {
            return;
        };
        let Some(mut config) =
            surface.get_default_config(&self.gpu.adapter, self.size.0, self.size.1)
        else {
            return;
        };
        // A non-sRGB format: the shader encodes sRGB itself, identically on every backend.
        let caps = surface.get_capabilities(&self.gpu.adapter);
        if let Some(plain) = caps.formats.iter().find(|f| !f.is_srgb()) {
            config.format = *plain;
        }
        config.alpha_mode = wgpu::CompositeAlphaMode::Opaque;
        if !caps.alpha_modes.contains(&config.alpha_mode) {
            config.alpha_mode = caps.alpha_modes[0];
        }
        surface.configure(&self.gpu.device, &config);
        self.surface_format = Some(config.format);
        self.dirty = true;
    }
}

fn bounds(points: &[[f32; 3]]) -> (glam::Vec3, glam::Vec3) {
    points.iter().fold(
        (glam::Vec3::splat(f32::MAX), glam::Vec3::splat(f32::MIN)),
        |(lo, hi), p| (lo.min(glam::Vec3::from(*p)), hi.max(glam::Vec3::from(*p))),
    )
}

/// Mean milliseconds per input change over `n` changes, each input swept over its range in
/// turn, `after_each` run after every change (the work timed besides the ROM evaluation); the
/// inputs are restored afterwards.
fn sweep_inputs(
    model: &mut Model,
    n: u32,
    mut after_each: impl FnMut(&mut Model),
) -> Result<f64, JsError> {
    let inputs = model.inputs();
    let saved: Vec<f64> = model.values().to_vec();
    let n = n.max(1);
    let start = now_ms();
    for k in 0..n {
        let input = &inputs[k as usize % inputs.len()];
        let t = (k as f64 + 0.5) / n as f64;
        model
            .set(&input.name, input.min + t * (input.max - input.min))
            .map_err(js_error)?;
        after_each(model);
    }
    let mean = (now_ms() - start) / f64::from(n);
    model.set_all(&saved).map_err(js_error)?;
    Ok(mean)
}
