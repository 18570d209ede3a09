//! The renderer, apart from the app (it knows meshes, a camera matrix and display options, not ROM
//! files): the lit, smooth-shaded skin with its optional displacement colour map and patient
//! texture, the overlays (threads, landmarks), the translucent "before" ghost, drawn with wgpu to
//! the page's canvas or to an offscreen texture that is read back (screenshots, tests).

mod bindings;
pub mod geometry;
pub mod gpu;
mod readback;

use std::collections::HashMap;

use glam::{Mat4, Vec3};

use bindings::{create_bind_group, create_bind_group_layout, white_texture};
use wgpu::util::DeviceExt;

pub use bindings::decode_jpeg;
pub use geometry::{OverlayMesh, ShadedVertex};
pub use gpu::{BackendChoice, Gpu};

/// Multisampling of every colour and depth target: smooth silhouettes on both backends.
const SAMPLES: u32 = 4;
const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth24Plus;
/// The format of offscreen renders and of their read-back pixels (RGBA, 8 bits, sRGB-encoded by
/// the shader).
pub const READBACK_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;

/// What one frame shows and from where.
#[derive(Clone, Copy, Debug)]
pub struct Scene {
    /// World (mm) to clip space.
    pub view_proj: Mat4,
    /// The camera position (mm), for the specular highlight.
    pub eye: Vec3,
    /// Towards the key light, world frame.
    pub light_dir: Vec3,
    /// Weight of the displacement colour map over the skin or texture, 0 (off) to 1 (opaque).
    pub colormap_weight: f32,
    /// Sample the patient's texture instead of the flat skin tone.
    pub use_texture: bool,
    /// Draw the rest shape translucent over the displaced one.
    pub ghost: bool,
    /// Draw the overlays (threads, landmark markers).
    pub overlay: bool,
    /// Skin tone when there is no texture, linear RGB.
    pub skin_tone: [f32; 3],
    pub background: wgpu::Color,
}

impl Default for Scene {
    fn default() -> Self {
        Scene {
            view_proj: Mat4::IDENTITY,
            eye: Vec3::new(0.0, 0.0, 1.0),
            light_dir: Vec3::new(0.4, 0.6, 0.7),
            colormap_weight: 0.0,
            use_texture: false,
            ghost: false,
            overlay: true,
            skin_tone: [0.72, 0.47, 0.36],
            background: wgpu::Color {
                r: 0.09,
                g: 0.10,
                b: 0.12,
                a: 1.0,
            },
        }
    }
}

/// The uniform block of `shade.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Globals {
    view_proj: [[f32; 4]; 4],
    eye: [f32; 4],
    light_dir: [f32; 4],
    skin: [f32; 4],
    params: [f32; 4],
}

/// Ghost colour and opacity of the rest ("before") shape.
const GHOST_TONE: [f32; 4] = [0.55, 0.75, 1.0, 0.28];

struct Pipelines {
    skin: wgpu::RenderPipeline,
    ghost: wgpu::RenderPipeline,
    overlay: wgpu::RenderPipeline,
}

struct Targets {
    size: (u32, u32),
    format: wgpu::TextureFormat,
    color: wgpu::TextureView,
    depth: wgpu::TextureView,
}

struct SkinBuffers {
    vertices: wgpu::Buffer,
    rest: wgpu::Buffer,
    uvs: wgpu::Buffer,
    indices: wgpu::Buffer,
    index_count: u32,
    vertex_count: usize,
}

struct OverlayBuffers {
    vertices: wgpu::Buffer,
    indices: wgpu::Buffer,
    index_count: u32,
}

/// Draws the face. Create one per [`Gpu`]; feed it a mesh with [`Renderer::set_mesh`], the
/// displaced vertices with [`Renderer::update_skin`] on every change, and draw with
/// [`Renderer::render`] or [`Renderer::render_to_rgba`].
pub struct Renderer {
    device: wgpu::Device,
    queue: wgpu::Queue,
    shader: wgpu::ShaderModule,
    bind_group_layout: wgpu::BindGroupLayout,
    pipeline_layout: wgpu::PipelineLayout,
    pipelines: HashMap<wgpu::TextureFormat, Pipelines>,
    targets: Option<Targets>,
    main_uniforms: wgpu::Buffer,
    ghost_uniforms: wgpu::Buffer,
    main_bind_group: wgpu::BindGroup,
    ghost_bind_group: wgpu::BindGroup,
    texture_view: wgpu::TextureView,
    sampler: wgpu::Sampler,
    skin: Option<SkinBuffers>,
    overlay: Option<OverlayBuffers>,
}

impl Renderer {
    pub fn new(gpu: &Gpu) -> Renderer {
        let device = gpu.device.clone();
        let queue = gpu.queue.clone();
        let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("shade.wgsl"),
            source: wgpu::ShaderSource::Wgsl(include_str!("shade.wgsl").into()),
        });
        let bind_group_layout = create_bind_group_layout(&device);
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("facetwin"),
            bind_group_layouts: &[Some(&bind_group_layout)],
            immediate_size: 0,
        });
        let uniforms = |label| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: std::mem::size_of::<Globals>() as u64,
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            })
        };
        let main_uniforms = uniforms("globals");
        let ghost_uniforms = uniforms("ghost globals");
        let sampler = device.create_sampler(&wgpu::SamplerDescriptor {
            label: Some("skin texture"),
            mag_filter: wgpu::FilterMode::Linear,
            min_filter: wgpu::FilterMode::Linear,
            address_mode_u: wgpu::AddressMode::ClampToEdge,
            address_mode_v: wgpu::AddressMode::ClampToEdge,
            ..Default::default()
        });
        let texture_view = white_texture(&device, &queue);
        let bind = |buffer: &wgpu::Buffer| {
            create_bind_group(&device, &bind_group_layout, buffer, &texture_view, &sampler)
        };
        let main_bind_group = bind(&main_uniforms);
        let ghost_bind_group = bind(&ghost_uniforms);
        Renderer {
            device,
            queue,
            shader,
            bind_group_layout,
            pipeline_layout,
            pipelines: HashMap::new(),
            targets: None,
            main_uniforms,
            ghost_uniforms,
            main_bind_group,
            ghost_bind_group,
            texture_view,
            sampler,
            skin: None,
            overlay: None,
        }
    }

    /// Sets the skin's topology: rest positions (mm), counter-clockwise triangles and texture
    /// coordinates (one per vertex, or none), with smooth normals over these triangles. Clears
    /// the displacement.
    pub fn set_mesh(
        &mut self,
        rest: &[[f32; 3]],
        triangles: &[[u32; 3]],
        uvs: Option<&[[f32; 2]]>,
    ) {
        let zero = vec![[0.0f32; 3]; rest.len()];
        let (mut positions, mut normals, mut rest_vertices) = (Vec::new(), Vec::new(), Vec::new());
        geometry::shade_skin(
            rest,
            &zero,
            triangles,
            0.0,
            &mut positions,
            &mut normals,
            &mut rest_vertices,
        );
        self.set_skin(&rest_vertices, triangles, uvs);
    }

    /// Sets the skin from its shaded rest vertices (the "before" ghost and the first frame),
    /// triangles over them and their UVs (one per vertex, or none): for a skin split at texture
    /// seams, whose normals must come from the unsplit surface (see `rom::render_mesh`).
    pub fn set_skin(
        &mut self,
        rest_vertices: &[ShadedVertex],
        triangles: &[[u32; 3]],
        uvs: Option<&[[f32; 2]]>,
    ) {
        let n = rest_vertices.len();
        let no_uvs;
        let uvs = match uvs {
            Some(uvs) if uvs.len() == n => uvs,
            _ => {
                no_uvs = vec![[0.0f32; 2]; n];
                &no_uvs
            }
        };
        let init = |label, contents: &[u8], usage| {
            self.device
                .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some(label),
                    contents,
                    usage,
                })
        };
        let vertex_usage = wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::COPY_DST;
        self.skin = Some(SkinBuffers {
            vertices: init("skin", bytemuck::cast_slice(rest_vertices), vertex_usage),
            rest: init(
                "rest skin",
                bytemuck::cast_slice(rest_vertices),
                vertex_usage,
            ),
            uvs: init(
                "skin uv",
                bytemuck::cast_slice(uvs),
                wgpu::BufferUsages::VERTEX,
            ),
            indices: init(
                "skin triangles",
                bytemuck::cast_slice(triangles),
                wgpu::BufferUsages::INDEX,
            ),
            index_count: (triangles.len() * 3) as u32,
            vertex_count: n,
        });
        self.overlay = None;
    }

    /// Uploads the displaced skin (one vertex per rest vertex, see [`geometry::shade_skin`] and
    /// `web::app::Model::vertices`).
    pub fn update_skin(&mut self, vertices: &[ShadedVertex]) -> Result<(), String> {
        let skin = self.skin.as_ref().ok_or("no mesh has been set")?;
        if vertices.len() != skin.vertex_count {
            return Err(format!(
                "the skin has {} vertices, {} were given",
                skin.vertex_count,
                vertices.len()
            ));
        }
        self.queue
            .write_buffer(&skin.vertices, 0, bytemuck::cast_slice(vertices));
        Ok(())
    }

    /// Uploads the overlay triangles (threads, markers); an empty mesh draws nothing.
    pub fn update_overlay(&mut self, overlay: &OverlayMesh) {
        if overlay.indices.is_empty() {
            self.overlay = None;
            return;
        }
        let vertex_bytes: &[u8] = bytemuck::cast_slice(&overlay.vertices);
        let index_bytes: &[u8] = bytemuck::cast_slice(&overlay.indices);
        let fits = self.overlay.as_ref().is_some_and(|o| {
            o.vertices.size() >= vertex_bytes.len() as u64
                && o.indices.size() >= index_bytes.len() as u64
        });
        if !fits {
            let create = |label, size: usize, usage| {
                self.device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some(label),
                    size: (size.next_power_of_two().max(256)) as u64,
                    usage: usage | wgpu::BufferUsages::COPY_DST,
                    mapped_at_creation: false,
                })
            };
            self.overlay = Some(OverlayBuffers {
                vertices: create("overlay", vertex_bytes.len(), wgpu::BufferUsages::VERTEX),
                indices: create(
                    "overlay triangles",
                    index_bytes.len(),
                    wgpu::BufferUsages::INDEX,
                ),
                index_count: 0,
            });
        }
        let buffers = self.overlay.as_mut().expect("created above");
        self.queue.write_buffer(&buffers.vertices, 0, vertex_bytes);
        self.queue.write_buffer(&buffers.indices, 0, index_bytes);
        buffers.index_count = overlay.indices.len() as u32;
    }

    /// Replaces the patient's texture with a decoded image (an `ImageBitmap` from the ROM's JPEG).
    pub fn set_texture_bitmap(&mut self, bitmap: web_sys::ImageBitmap) {
        let size = wgpu::Extent3d {
            width: bitmap.width().max(1),
            height: bitmap.height().max(1),
            depth_or_array_layers: 1,
        };
        let texture = self.create_skin_texture(size);
        self.queue.copy_external_image_to_texture(
            &wgpu::CopyExternalImageSourceInfo {
                source: wgpu::ExternalImageSource::ImageBitmap(bitmap),
                origin: wgpu::Origin2d::ZERO,
                flip_y: false,
            },
            wgpu::CopyExternalImageDestInfo {
                texture: &texture,
                mip_level: 0,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
                color_space: wgpu::PredefinedColorSpace::Srgb,
                premultiplied_alpha: false,
            },
            size,
        );
        self.use_texture(texture);
    }

    /// Replaces the patient's texture with RGBA8 pixels (sRGB), row by row from the top.
    pub fn set_texture_rgba(&mut self, width: u32, height: u32, rgba: &[u8]) -> Result<(), String> {
        if width == 0 || height == 0 || rgba.len() != (width * height * 4) as usize {
            return Err(format!(
                "a {width} x {height} texture needs {} bytes, {} were given",
                width * height * 4,
                rgba.len()
            ));
        }
        let size = wgpu::Extent3d {
            width,
            height,
            depth_or_array_layers: 1,
        };
        let texture = self.create_skin_texture(size);
        self.queue.write_texture(
            texture.as_image_copy(),
            rgba,
            wgpu::TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(width * 4),
                rows_per_image: Some(height),
            },
            size,
        );
        self.use_texture(texture);
        Ok(())
    }

    fn create_skin_texture(&self, size: wgpu::Extent3d) -> wgpu::Texture {
        self.device.create_texture(&wgpu::TextureDescriptor {
            label: Some("patient texture"),
            size,
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: wgpu::TextureFormat::Rgba8Unorm,
            // Copying an external image needs RENDER_ATTACHMENT on WebGPU.
            usage: wgpu::TextureUsages::TEXTURE_BINDING
                | wgpu::TextureUsages::COPY_DST
                | wgpu::TextureUsages::RENDER_ATTACHMENT,
            view_formats: &[],
        })
    }

    fn use_texture(&mut self, texture: wgpu::Texture) {
        self.texture_view = texture.create_view(&Default::default());
        self.main_bind_group = create_bind_group(
            &self.device,
            &self.bind_group_layout,
            &self.main_uniforms,
            &self.texture_view,
            &self.sampler,
        );
        self.ghost_bind_group = create_bind_group(
            &self.device,
            &self.bind_group_layout,
            &self.ghost_uniforms,
            &self.texture_view,
            &self.sampler,
        );
    }

    /// Draws a frame into `target` (a canvas texture or an offscreen one) of `format` and `size`.
    pub fn render(
        &mut self,
        target: &wgpu::TextureView,
        format: wgpu::TextureFormat,
        size: (u32, u32),
        scene: &Scene,
    ) {
        self.write_uniforms(scene);
        self.ensure_pipelines(format);
        self.ensure_targets(format, size);
        let mut encoder = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("frame"),
            });
        self.encode_pass(&mut encoder, target, format, scene);
        self.queue.submit([encoder.finish()]);
    }

    /// Draws a frame offscreen and returns its pixels: `width * height * 4` RGBA bytes, rows from
    /// the top, sRGB-encoded.
    pub async fn render_to_rgba(
        &mut self,
        width: u32,
        height: u32,
        scene: &Scene,
    ) -> Result<Vec<u8>, String> {
        let texture = self.device.create_texture(&wgpu::TextureDescriptor {
            label: Some("offscreen"),
            size: wgpu::Extent3d {
                width,
                height,
                depth_or_array_layers: 1,
            },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: READBACK_FORMAT,
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
            view_formats: &[],
        });
        let view = texture.create_view(&Default::default());
        self.render(&view, READBACK_FORMAT, (width, height), scene);
        readback::read_rgba8(&self.device, &self.queue, &texture).await
    }

    /// Whether the device still works: maps a small buffer (see `readback::check_device`).
    pub async fn check_device(&self) -> Result<(), String> {
        readback::check_device(&self.device, &self.queue).await
    }

    fn write_uniforms(&self, scene: &Scene) {
        let [r, g, b] = scene.skin_tone;
        let main = Globals {
            view_proj: scene.view_proj.to_cols_array_2d(),
            eye: scene.eye.extend(1.0).into(),
            light_dir: scene.light_dir.extend(0.0).into(),
            skin: [r, g, b, 1.0],
            params: [
                scene.colormap_weight.clamp(0.0, 1.0),
                f32::from(u8::from(scene.use_texture)),
                0.0,
                0.0,
            ],
        };
        let ghost = Globals {
            skin: GHOST_TONE,
            params: [0.0, 0.0, 0.0, 0.0],
            ..main
        };
        self.queue
            .write_buffer(&self.main_uniforms, 0, bytemuck::bytes_of(&main));
        self.queue
            .write_buffer(&self.ghost_uniforms, 0, bytemuck::bytes_of(&ghost));
    }

    fn encode_pass(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        target: &wgpu::TextureView,
        format: wgpu::TextureFormat,
        scene: &Scene,
    ) {
        let targets = self.targets.as_ref().expect("ensure_targets ran");
        let pipelines = &self.pipelines[&format];
        let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("face"),
            color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                view: &targets.color,
                depth_slice: None,
                resolve_target: Some(target),
                ops: wgpu::Operations {
                    load: wgpu::LoadOp::Clear(scene.background),
                    store: wgpu::StoreOp::Discard,
                },
            })],
            depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                view: &targets.depth,
                depth_ops: Some(wgpu::Operations {
                    load: wgpu::LoadOp::Clear(1.0),
                    store: wgpu::StoreOp::Discard,
                }),
                stencil_ops: None,
            }),
            timestamp_writes: None,
            occlusion_query_set: None,
            multiview_mask: None,
        });
        let Some(skin) = &self.skin else {
            return;
        };
        pass.set_bind_group(0, &self.main_bind_group, &[]);
        pass.set_pipeline(&pipelines.skin);
        pass.set_vertex_buffer(0, skin.vertices.slice(..));
        pass.set_vertex_buffer(1, skin.uvs.slice(..));
        pass.set_index_buffer(skin.indices.slice(..), wgpu::IndexFormat::Uint32);
        pass.draw_indexed(0..skin.index_count, 0, 0..1);
        if let (true, Some(overlay)) = (scene.overlay, &self.overlay) {
            pass.set_pipeline(&pipelines.overlay);
            pass.set_vertex_buffer(0, overlay.vertices.slice(..));
            pass.set_index_buffer(overlay.indices.slice(..), wgpu::IndexFormat::Uint32);
            pass.draw_indexed(0..overlay.index_count, 0, 0..1);
        }
        if scene.ghost {
            pass.set_bind_group(0, &self.ghost_bind_group, &[]);
            pass.set_pipeline(&pipelines.ghost);
            pass.set_vertex_buffer(0, skin.rest.slice(..));
            pass.set_vertex_buffer(1, skin.uvs.slice(..));
            pass.set_index_buffer(skin.indices.slice(..), wgpu::IndexFormat::Uint32);
            pass.draw_indexed(0..skin.index_count, 0, 0..1);
        }
    }

    fn ensure_targets(&mut self, format: wgpu::TextureFormat, size: (u32, u32)) {
        let size = (size.0.max(1), size.1.max(1));
        if self
            .targets
            .as_ref()
            .is_some_and(|t| t.size == size && t.format == format)
        {
            return;
        }
        let texture = |label, format, usage| {
            self.device
                .create_texture(&wgpu::TextureDescriptor {
                    label: Some(label),
                    size: wgpu::Extent3d {
                        width: size.0,
                        height: size.1,
                        depth_or_array_layers: 1,
                    },
                    mip_level_count: 1,
                    sample_count: SAMPLES,
                    dimension: wgpu::TextureDimension::D2,
                    format,
                    usage,
                    view_formats: &[],
                })
                .create_view(&Default::default())
        };
        self.targets = Some(Targets {
            size,
            format,
            color: texture(
                "msaa colour",
                format,
                wgpu::TextureUsages::RENDER_ATTACHMENT,
            ),
            depth: texture(
                "depth",
                DEPTH_FORMAT,
                wgpu::TextureUsages::RENDER_ATTACHMENT,
            ),
        });
    }

    fn ensure_pipelines(&mut self, format: wgpu::TextureFormat) {
        if self.pipelines.contains_key(&format) {
            return;
        }
        let skin_buffers = [Some(ShadedVertex::layout()), Some(geometry::uv_layout())];
        let overlay_buffers = [Some(ShadedVertex::layout())];
        let pipelines = Pipelines {
            skin: self.pipeline(format, "vs_skin", "fs_skin", &skin_buffers, false),
            ghost: self.pipeline(format, "vs_skin", "fs_skin", &skin_buffers, true),
            overlay: self.pipeline(format, "vs_overlay", "fs_overlay", &overlay_buffers, false),
        };
        self.pipelines.insert(format, pipelines);
    }

    fn pipeline(
        &self,
        format: wgpu::TextureFormat,
        vertex_entry: &str,
        fragment_entry: &str,
        buffers: &[Option<wgpu::VertexBufferLayout<'_>>],
        translucent: bool,
    ) -> wgpu::RenderPipeline {
        self.device
            .create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some(fragment_entry),
                layout: Some(&self.pipeline_layout),
                vertex: wgpu::VertexState {
                    module: &self.shader,
                    entry_point: Some(vertex_entry),
                    compilation_options: Default::default(),
                    buffers,
                },
                primitive: wgpu::PrimitiveState {
                    topology: wgpu::PrimitiveTopology::TriangleList,
                    front_face: wgpu::FrontFace::Ccw,
                    // Face scans are open surfaces: both sides are drawn (and lit, see the shader).
                    cull_mode: None,
                    ..Default::default()
                },
                depth_stencil: Some(wgpu::DepthStencilState {
                    format: DEPTH_FORMAT,
                    depth_write_enabled: Some(!translucent),
                    depth_compare: Some(wgpu::CompareFunction::LessEqual),
                    stencil: Default::default(),
                    bias: Default::default(),
                }),
                multisample: wgpu::MultisampleState {
                    count: SAMPLES,
                    ..Default::default()
                },
                fragment: Some(wgpu::FragmentState {
                    module: &self.shader,
                    entry_point: Some(fragment_entry),
                    compilation_options: Default::default(),
                    targets: &[Some(wgpu::ColorTargetState {
                        format,
                        blend: Some(if translucent {
                            wgpu::BlendState::ALPHA_BLENDING
                        } else {
                            wgpu::BlendState::REPLACE
                        }),
                        write_mask: wgpu::ColorWrites::ALL,
                    })],
                }),
                multiview_mask: None,
                cache: None,
            })
    }
}
