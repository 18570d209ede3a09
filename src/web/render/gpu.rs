//! Getting a GPU in the browser: WebGPU where the browser offers an adapter, WebGL2 otherwise,
//! decided at run time (or forced, for the tests).

use std::sync::{Arc, Mutex};

use wasm_bindgen::JsCast;

/// Which browser graphics API to use.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BackendChoice {
    /// WebGPU when `navigator.gpu` gives an adapter, else WebGL2.
    Auto,
    /// WebGPU only (fails where the browser has none).
    WebGpu,
    /// WebGL2 only, even where WebGPU exists.
    WebGl2,
}

impl BackendChoice {
    /// Parses "auto", "webgpu" or "webgl2" (as in the page's `?backend=` parameter).
    pub fn parse(text: &str) -> Result<Self, String> {
        match text.to_ascii_lowercase().as_str() {
            "" | "auto" => Ok(Self::Auto),
            "webgpu" => Ok(Self::WebGpu),
            "webgl" | "webgl2" | "gl" => Ok(Self::WebGl2),
            other => Err(format!(
                "unknown graphics backend {other:?}: use auto, webgpu or webgl2"
            )),
        }
    }
}

/// A device and queue, the adapter's description, and the canvas surface when there is one.
pub struct Gpu {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub adapter: wgpu::Adapter,
    /// `Backend::BrowserWebGpu` or `Backend::Gl` (WebGL2).
    pub backend: wgpu::Backend,
    pub surface: Option<wgpu::Surface<'static>>,
    /// Why the device was lost, once it is: a lost device fails every later call (buffers cannot
    /// be mapped, frames are not shown), so the page checks this and says so or starts over.
    lost: Arc<Mutex<Option<String>>>,
}

impl Gpu {
    /// Opens a device. With a canvas, also creates its presentation surface (WebGL2 always needs
    /// one: without a canvas a detached one is made, enough for offscreen rendering).
    pub async fn new(
        choice: BackendChoice,
        canvas: Option<web_sys::HtmlCanvasElement>,
    ) -> Result<Gpu, String> {
        let webgpu_error = match choice {
            BackendChoice::WebGl2 => None,
            BackendChoice::Auto | BackendChoice::WebGpu => {
                match Self::new_webgpu(canvas.clone()).await {
                    Ok(gpu) => return Ok(gpu),
                    Err(error) if choice == BackendChoice::WebGpu => return Err(error),
                    Err(error) => Some(error),
                }
            }
        };
        // A canvas that has handed out a "webgpu" context cannot give a "webgl2" one: WebGPU is
        // tried without touching the canvas until an adapter exists, so the canvas is still clean.
        Self::new_webgl2(canvas)
            .await
            .map_err(|error| match webgpu_error {
                Some(first) => format!("{first}; and {error}"),
                None => error,
            })
    }

    /// A short name of the backend in use: "WebGPU" or "WebGL2".
    pub fn backend_name(&self) -> &'static str {
        backend_name(self.backend)
    }

    async fn new_webgpu(canvas: Option<web_sys::HtmlCanvasElement>) -> Result<Gpu, String> {
        if !wgpu::util::is_browser_webgpu_supported().await {
            return Err("this browser offers no WebGPU adapter".into());
        }
        let instance = wgpu::util::new_instance_with_webgpu_detection(instance_descriptor(
            wgpu::Backends::BROWSER_WEBGPU,
        ))
        .await;
        let adapter = instance
            .request_adapter(&wgpu::RequestAdapterOptions {
                power_preference: wgpu::PowerPreference::HighPerformance,
                ..Default::default()
            })
            .await
            .map_err(|e| format!("WebGPU: no adapter ({e})"))?;
        let surface = match canvas {
            Some(canvas) => Some(
                instance
                    .create_surface(wgpu::SurfaceTarget::Canvas(canvas))
                    .map_err(|e| format!("WebGPU: cannot use the canvas ({e})"))?,
            ),
            None => None,
        };
        Self::open(adapter, surface).await
    }

    async fn new_webgl2(canvas: Option<web_sys::HtmlCanvasElement>) -> Result<Gpu, String> {
        let canvas = match canvas {
            Some(canvas) => canvas,
            None => detached_canvas()?,
        };
        let instance = wgpu::Instance::new(instance_descriptor(wgpu::Backends::GL));
        let surface = instance
            .create_surface(wgpu::SurfaceTarget::Canvas(canvas))
            .map_err(|e| format!("WebGL2: cannot use the canvas ({e})"))?;
        let adapter = instance
            .request_adapter(&wgpu::RequestAdapterOptions {
                power_preference: wgpu::PowerPreference::HighPerformance,
                force_fallback_adapter: false,
                compatible_surface: Some(&surface),
                ..Default::default()
            })
            .await
            .map_err(|e| format!("WebGL2: no adapter ({e})"))?;
        Self::open(adapter, Some(surface)).await
    }

    async fn open(
        adapter: wgpu::Adapter,
        surface: Option<wgpu::Surface<'static>>,
    ) -> Result<Gpu, String> {
        let backend = adapter.get_info().backend;
        // The WebGL2 limits are the least common denominator; raise the texture sizes to what the
        // adapter has so a large canvas or patient photograph still fits.
        let limits = wgpu::Limits::downlevel_webgl2_defaults().using_resolution(adapter.limits());
        let (device, queue) = adapter
            .request_device(&wgpu::DeviceDescriptor {
                label: Some("facetwin"),
                required_limits: limits,
                ..Default::default()
            })
            .await
            .map_err(|e| format!("{}: cannot open the device ({e})", backend_name(backend)))?;
        let lost = watch_device(&device, backend);
        Ok(Gpu {
            device,
            queue,
            adapter,
            backend,
            surface,
            lost,
        })
    }

    /// Why the device was lost (`None` while it works).
    pub fn lost(&self) -> Option<String> {
        self.lost.lock().ok().and_then(|reason| reason.clone())
    }
}

/// Records a device loss, and logs validation and out-of-memory errors to the console instead of
/// wgpu's default of panicking (a panic would leave the page's app borrowed for good).
fn watch_device(device: &wgpu::Device, backend: wgpu::Backend) -> Arc<Mutex<Option<String>>> {
    let lost = Arc::new(Mutex::new(None));
    let slot = lost.clone();
    let name = backend_name(backend);
    device.set_device_lost_callback(move |reason, message| {
        let text = match reason {
            // Dropped by the page itself (it starts over on a new canvas): nothing to report.
            wgpu::DeviceLostReason::Destroyed => format!("the {name} device was destroyed"),
            wgpu::DeviceLostReason::Unknown => {
                let text = format!("the {name} device was lost: {message}");
                web_sys::console::error_1(&format!("facetwin: {text}").into());
                text
            }
        };
        if let Ok(mut lost) = slot.lock() {
            lost.get_or_insert(text);
        }
    });
    device.on_uncaptured_error(Arc::new(move |error| {
        web_sys::console::error_1(&format!("facetwin: {name} error: {error}").into());
    }));
    lost
}

/// "WebGPU", "WebGL2" or the wgpu name of another backend.
pub fn backend_name(backend: wgpu::Backend) -> &'static str {
    match backend {
        wgpu::Backend::BrowserWebGpu => "WebGPU",
        wgpu::Backend::Gl => "WebGL2",
        other => other.to_str(),
    }
}

fn instance_descriptor(backends: wgpu::Backends) -> wgpu::InstanceDescriptor {
    let mut descriptor = wgpu::InstanceDescriptor::new_without_display_handle();
    descriptor.backends = backends;
    descriptor
}

fn detached_canvas() -> Result<web_sys::HtmlCanvasElement, String> {
    web_sys::window()
        .and_then(|w| w.document())
        .and_then(|d| d.create_element("canvas").ok())
        .and_then(|e| e.dyn_into::<web_sys::HtmlCanvasElement>().ok())
        .ok_or_else(|| "cannot create a canvas for WebGL2".to_string())
}
