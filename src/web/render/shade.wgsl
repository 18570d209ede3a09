// facetwin: the skin and its overlays. Positions in mm; lighting is a head light (a key light
// from the viewer's upper left plus a little fill), colours are blended in linear space and
// encoded to sRGB by hand because the colour targets are non-sRGB formats on every backend.

struct Globals {
    view_proj: mat4x4<f32>,
    eye: vec4<f32>,
    light_dir: vec4<f32>,
    // rgb: skin tone (linear) when there is no texture; a: opacity (the "before" ghost is < 1).
    skin: vec4<f32>,
    // x: weight of the colour map over the skin, y: 1 to sample the patient's texture,
    // z: 1 to shade with vertex colours only (overlays), w: unused.
    params: vec4<f32>,
};

@group(0) @binding(0) var<uniform> globals: Globals;
@group(0) @binding(1) var skin_texture: texture_2d<f32>;
@group(0) @binding(2) var skin_sampler: sampler;

struct VertexIn {
    @location(0) position: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) color: vec4<f32>,
    @location(3) uv: vec2<f32>,
};

struct OverlayIn {
    @location(0) position: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) color: vec4<f32>,
};

struct VertexOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) world: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) color: vec3<f32>,
    @location(3) uv: vec2<f32>,
    // The displacement's fraction of the colour map's full scale (0..1).
    @location(4) magnitude: f32,
};

fn srgb_to_linear(c: vec3<f32>) -> vec3<f32> {
    return pow(c, vec3<f32>(2.2));
}

fn linear_to_srgb(c: vec3<f32>) -> vec3<f32> {
    return pow(clamp(c, vec3<f32>(0.0), vec3<f32>(1.0)), vec3<f32>(1.0 / 2.2));
}

@vertex
fn vs_skin(v: VertexIn) -> VertexOut {
    var out: VertexOut;
    out.clip = globals.view_proj * vec4<f32>(v.position, 1.0);
    out.world = v.position;
    out.normal = v.normal;
    out.color = srgb_to_linear(v.color.rgb);
    out.uv = v.uv;
    out.magnitude = v.color.a;
    return out;
}

@vertex
fn vs_overlay(v: OverlayIn) -> VertexOut {
    var out: VertexOut;
    out.clip = globals.view_proj * vec4<f32>(v.position, 1.0);
    out.world = v.position;
    out.normal = v.normal;
    out.color = srgb_to_linear(v.color.rgb);
    out.uv = vec2<f32>(0.0);
    out.magnitude = 0.0;
    return out;
}

fn lit(base: vec3<f32>, world: vec3<f32>, normal_in: vec3<f32>, front: bool) -> vec3<f32> {
    // Open surfaces (a face mask) are seen from behind too: light the side facing the viewer.
    var n = normalize(normal_in);
    if (!front) {
        n = -n;
    }
    let view = normalize(globals.eye.xyz - world);
    let light = normalize(globals.light_dir.xyz);
    let diffuse = max(dot(n, light), 0.0);
    let fill = 0.25 * max(dot(n, view), 0.0);
    let half_vector = normalize(light + view);
    let specular = 0.12 * pow(max(dot(n, half_vector), 0.0), 32.0);
    return base * (0.18 + 0.72 * diffuse + fill) + vec3<f32>(specular);
}

@fragment
fn fs_skin(v: VertexOut, @builtin(front_facing) front: bool) -> @location(0) vec4<f32> {
    // The texture is an sRGB image stored in a non-sRGB texture: decode here. Sampled always
    // (uniform control flow), used only when the page asks for it.
    let texel = srgb_to_linear(textureSample(skin_texture, skin_sampler, v.uv).rgb);
    let textured = globals.params.y > 0.5;
    // Over the patient's face the map fades in with the displacement (full weight from a quarter
    // of full scale), so the unmoved skin keeps its own colour; over the skin tone it is opaque.
    let fade = select(1.0, clamp(4.0 * v.magnitude, 0.0, 1.0), textured);
    let base = mix(select(globals.skin.rgb, texel, textured), v.color, globals.params.x * fade);
    return vec4<f32>(linear_to_srgb(lit(base, v.world, v.normal, front)), globals.skin.a);
}

@fragment
fn fs_overlay(v: VertexOut, @builtin(front_facing) front: bool) -> @location(0) vec4<f32> {
    return vec4<f32>(linear_to_srgb(lit(v.color, v.world, v.normal, front)), 1.0);
}
