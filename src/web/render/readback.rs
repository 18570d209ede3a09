//! Reading an RGBA8 texture back to the CPU (screenshots and the pixel tests).

use std::cell::RefCell;
use std::rc::Rc;

use wasm_bindgen_futures::JsFuture;

/// Copies a single-sampled RGBA8 texture to memory: `width * height * 4` bytes, rows from the top.
pub async fn read_rgba8(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    texture: &wgpu::Texture,
) -> Result<Vec<u8>, String> {
    let (width, height) = (texture.width(), texture.height());
    let row_bytes = width * 4;
    // Texture-to-buffer copies need rows padded to 256 bytes.
    let padded_row =
        row_bytes.div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT) * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
    let buffer = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("readback"),
        size: u64::from(padded_row) * u64::from(height),
        usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
        mapped_at_creation: false,
    });
    let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
        label: Some("readback"),
    });
    encoder.copy_texture_to_buffer(
        texture.as_image_copy(),
        wgpu::TexelCopyBufferInfo {
            buffer: &buffer,
            layout: wgpu::TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(padded_row),
                rows_per_image: Some(height),
            },
        },
        texture.size(),
    );
    queue.submit([encoder.finish()]);
    map_for_reading(device, &buffer).await?;
    let pixels = {
        let mapped = buffer
            .slice(..)
            .get_mapped_range()
            .map_err(|e| format!("reading the frame back failed: {e}"))?;
        let mut pixels = Vec::with_capacity((row_bytes * height) as usize);
        for row in mapped.chunks_exact(padded_row as usize) {
            pixels.extend_from_slice(&row[..row_bytes as usize]);
        }
        pixels
    };
    buffer.unmap();
    Ok(pixels)
}

/// Maps a small buffer and waits for it: a device that was lost (or that the browser cannot show
/// frames of) fails here, where a frame drawn to the canvas would fail silently.
pub async fn check_device(device: &wgpu::Device, queue: &wgpu::Queue) -> Result<(), String> {
    let buffer = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("device check"),
        size: wgpu::COPY_BUFFER_ALIGNMENT,
        usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
        mapped_at_creation: false,
    });
    queue.submit([]);
    map_for_reading(device, &buffer).await?;
    buffer.unmap();
    Ok(())
}

/// Maps a buffer for reading and waits for it without blocking the page: WebGPU calls back from
/// the browser's event loop, WebGL (wgpu-core) when the device is polled, and WebGL cannot block
/// on a fence (its client wait timeout is 0), so the device is polled between short sleeps.
async fn map_for_reading(device: &wgpu::Device, buffer: &wgpu::Buffer) -> Result<(), String> {
    let outcome: Rc<RefCell<Option<Result<(), String>>>> = Rc::new(RefCell::new(None));
    let slot = outcome.clone();
    buffer.map_async(wgpu::MapMode::Read, .., move |result| {
        *slot.borrow_mut() = Some(result.map_err(|e| e.to_string()));
    });
    let mut waited_ms = 0;
    loop {
        device
            .poll(wgpu::PollType::Poll)
            .map_err(|e| format!("waiting for the GPU failed: {e}"))?;
        if let Some(result) = outcome.borrow_mut().take() {
            return result.map_err(|e| format!("reading the frame back failed: {e}"));
        }
        if waited_ms > MAX_WAIT_MS {
            return Err(format!(
                "reading the frame back failed: the GPU did not finish within {} s",
                MAX_WAIT_MS / 1000
            ));
        }
        sleep_ms(POLL_INTERVAL_MS).await?;
        waited_ms += POLL_INTERVAL_MS;
    }
}

const POLL_INTERVAL_MS: i32 = 2;
/// Software rendering (SwiftShader) of a large frame can take seconds; more means a lost device.
const MAX_WAIT_MS: i32 = 30_000;

/// Yields to the browser's event loop for about `ms` milliseconds.
async fn sleep_ms(ms: i32) -> Result<(), String> {
    let window = web_sys::window().ok_or("no window to wait in")?;
    let mut scheduled = Ok(0);
    let promise = js_sys::Promise::new(&mut |resolve, _reject| {
        scheduled = window.set_timeout_with_callback_and_timeout_and_arguments_0(&resolve, ms);
    });
    scheduled.map_err(|e| format!("cannot schedule a timer: {e:?}"))?;
    JsFuture::from(promise)
        .await
        .map(|_| ())
        .map_err(|e| format!("timer failed: {e:?}"))
}
