// The page's renderer: WebGL2, one context per canvas. A panel is the proxy (scene-linear Rec.709 half
// floats from the service, in an RGB16F texture) relit in a fragment shader, ×2^exposure and encoded for
// display (sRGB, or a view of the config baked to a 3D LUT by the service). The relight of a matrix method
// is the plan's 3x3; the bilinear method's is evaluated here from its 27 coefficients: the paper's transfer
// control (section 6) on the coefficients, c ⊘ old with ⊘'s regularisation policy, then ⊗ new (section
// 4.3: one matrix per constant light), so that α and the blend need nothing from the service.
// The ΔE00 map of two panels is a shader too (CIELAB, D65 white, CIEDE2000, the example sheet's ramp).

const VERTEX_COMMON = `#version 300 es
precision highp float;
precision highp int;
// one panel's relight, as the page's state gives it
struct Relight {
  int mode;          // 0: a 3x3 on the pixels (matrix); 1: bilinear, evaluated here
  mat3 matrix;       // mode 0
  vec3 K[9];         // mode 1: K[3e + c] = (k^c_{e,0}, k^c_{e,1}, k^c_{e,2}): row c of the paper's K_e
  int control;       // 0: the coefficients as they are; 1: transfer α per channel; 2: blend t
  vec3 alpha;
  float blend;
  vec3 lightOld, lightNew;  // r,g,b in the working space
  mat3 toWorking, fromWorking;
  float threshold;   // ⊘: below this conditioning the quotient is regularised (relight.operators)
};

// The operator matrix sum_e a_e K_e (eq. 7) of coefficients k, as a GLSL matrix (columns).
mat3 operatorMatrix(vec3 a, vec3 k[9]) {
  vec3 rows[3];
  for (int c = 0; c < 3; c++) rows[c] = a.r * k[c] + a.g * k[3 + c] + a.b * k[6 + c];
  return transpose(mat3(rows[0], rows[1], rows[2]));
}

// ⊘ by a constant divisor: inverse(A), or (AᵀA + μ²I)⁻¹Aᵀ with μ = threshold·||A||_F/√3 when its
// conditioning 3√3|det A|/||A||_F³ is under the threshold; 0 for A = 0 (relight.operators.division_matrix).
mat3 divisionMatrix(vec3 a, vec3 k[9], float threshold) {
  mat3 m = operatorMatrix(a, k);
  float norm2 = dot(m[0], m[0]) + dot(m[1], m[1]) + dot(m[2], m[2]);
  if (norm2 == 0.0) return mat3(0.0);
  float score = sqrt(27.0) * abs(determinant(m)) / (norm2 * sqrt(norm2));
  if (score >= threshold) return inverse(m);
  mat3 mt = transpose(m);
  return inverse(mt * m + (threshold * threshold / 3.0 * norm2) * mat3(1.0)) * mt;
}

// The transfer control (section 6.2): k'^i_{i,i} = 1 - α_i, k'^i_{j,k} = β_i k^i_{j,k}, β_i = α_i/(1 - k^i_{i,i});
// the blend t is α_i = t (1 - k^i_{i,i}), i.e. β_i = t.
void controlled(Relight r, out vec3 k[9]) {
  for (int i = 0; i < 9; i++) k[i] = r.K[i];
  if (r.control == 0) return;
  for (int i = 0; i < 3; i++) {
    float kii = r.K[3 * i + i][i];
    float a = r.control == 1 ? r.alpha[i] : r.blend * (1.0 - kii);
    float beta = r.control == 2 ? r.blend : (a != 0.0 ? a / (1.0 - kii) : 0.0);
    for (int e = 0; e < 3; e++) k[3 * e + i] *= beta;
    k[3 * i + i][i] = 1.0 - a;
  }
}

// The panel's two matrices: pixels -> (c ⊘ old) in the working space, then -> ⊗ new, back to the pixels.
void relightMatrices(Relight r, out mat3 divide, out mat3 multiply) {
  if (r.mode == 0) {
    divide = mat3(1.0);
    multiply = r.matrix;
    return;
  }
  vec3 k[9];
  controlled(r, k);
  divide = divisionMatrix(r.lightOld, k, r.threshold) * r.toWorking;
  multiply = r.fromWorking * operatorMatrix(r.lightNew, k);
}

const vec2 CORNERS[3] = vec2[3](vec2(-1.0, -1.0), vec2(3.0, -1.0), vec2(-1.0, 3.0));
out vec2 vUv;  // texture coordinates: (0, 0) is the image's top left
void corner() {
  vec2 p = CORNERS[gl_VertexID];
  gl_Position = vec4(p, 0.0, 1.0);
  vUv = vec2(0.5 * (p.x + 1.0), 0.5 * (1.0 - p.y));
}
`;

const RELIGHT_VERTEX = `${VERTEX_COMMON}
uniform Relight uRelight;
flat out mat3 vDivide;
flat out mat3 vMultiply;
void main() {
  corner();
  relightMatrices(uRelight, vDivide, vMultiply);
}
`;

const DELTA_VERTEX = `${VERTEX_COMMON}
uniform Relight uRelightA;
uniform Relight uRelightB;
flat out mat3 vDivideA;
flat out mat3 vMultiplyA;
flat out mat3 vDivideB;
flat out mat3 vMultiplyB;
void main() {
  corner();
  relightMatrices(uRelightA, vDivideA, vMultiplyA);
  relightMatrices(uRelightB, vDivideB, vMultiplyB);
}
`;

// A view's copy of an image at the view's size (GPUView._resampled): the filtered sample a pass would take,
// stored with the image's top row first, as the service's grids are.
const COPY_VERTEX = `#version 300 es
const vec2 CORNERS[3] = vec2[3](vec2(-1.0, -1.0), vec2(3.0, -1.0), vec2(-1.0, 3.0));
out vec2 vUv;
void main() {
  vec2 p = CORNERS[gl_VertexID];
  gl_Position = vec4(p, 0.0, 1.0);
  vUv = 0.5 * (p + 1.0);  // the target's first row is the image's top
}
`;
const COPY_FRAGMENT = `#version 300 es
precision highp float;
uniform sampler2D uImage;
in vec2 vUv;
out vec4 outColor;
void main() { outColor = vec4(texture(uImage, vUv).rgb, 1.0); }
`;

// EXACT (a #define): 1 when the target is the texture's size: a texel fetch, no filtering (cheaper).
const FETCH = `
vec3 fetch(sampler2D image) {
#if EXACT == 1
  ivec2 size = textureSize(image, 0);
  return texelFetch(image, ivec2(int(gl_FragCoord.x), size.y - 1 - int(gl_FragCoord.y)), 0).rgb;
#else
  return texture(image, vUv).rgb;
#endif
}
`;

// DISPLAY (a #define of the program: SwiftShader runs both sides of a branch, so each variant is its own
// program): 0 linear (for checks), 1 clip and the sRGB encoding, 2 the view's 3D LUT.
const DISPLAY = `
uniform highp sampler3D uLut;
uniform vec2 uShaper;          // the LUT's log2 shaper: lowest and highest stop (relight_server.gpu_data)
// The sRGB encoding; above the linear toe, 1.055 v^(1/2.4) - 0.055 as a least-squares fit in √v, ⁴√v, ⁸√v
// and v (over 4 million points of [0.0031308, 1]: within 0.015 of a code of 255): three square roots cost
// SwiftShader less than one pow.
vec3 srgb(vec3 v) {
  v = clamp(v, 0.0, 1.0);
  vec3 s1 = sqrt(v), s2 = sqrt(s1), s3 = sqrt(s2);
  vec3 curve = 0.6445602067982049 * s1 + 0.7099462183695013 * s2 - 0.3360518811309625 * s3 - 0.018485844491825637 * v;
  return mix(12.92 * v, curve, step(vec3(0.0031308), v));
}
vec3 display(vec3 rgb) {
#if DISPLAY == 0
  return rgb;
#elif DISPLAY == 1
  return srgb(rgb);
#else
  float lo = exp2(uShaper.x);
  vec3 s = clamp((log2(max(rgb, 0.0) + lo) - uShaper.x) / (uShaper.y - uShaper.x), 0.0, 1.0);
  float n = float(textureSize(uLut, 0).x);
  return texture(uLut, (s * (n - 1.0) + 0.5) / n).rgb;  // texel centres: the grid's points
#endif
}
`;

const RELIGHT_FRAGMENT = `#version 300 es
precision highp float;
precision highp int;
uniform sampler2D uImage;      // what the panel relights (or the service's relit proxy, with an identity)
uniform float uGain;           // 2^exposure, in scene-linear Rec.709
in vec2 vUv;
flat in mat3 vDivide;
flat in mat3 vMultiply;
out vec4 outColor;
${FETCH}
${DISPLAY}
void main() {
  vec3 c = fetch(uImage);
  vec3 rgb = vMultiply * (vDivide * c);  // (c ⊘ old) ⊗ new, or the plan's matrix
  outColor = vec4(display(rgb * uGain), 1.0);
}
`;

const DELTA_FRAGMENT = `#version 300 es
precision highp float;
precision highp int;
uniform sampler2D uImageA;
uniform sampler2D uImageB;
uniform float uGain;
uniform float uTop;            // ΔE00 shown white
// VALUES (a #define): 1, ΔE00 itself in red (a float target, for the statistics); 0, the ramp
uniform mat3 uToXYZ;           // scene-linear Rec.709 -> CIE XYZ
uniform vec3 uWhite;           // D65's XYZ
in vec2 vUv;
flat in mat3 vDivideA;
flat in mat3 vMultiplyA;
flat in mat3 vDivideB;
flat in mat3 vMultiplyB;
out vec4 outColor;
${FETCH}
vec3 lab(vec3 xyz) {
  vec3 t = xyz / uWhite;
  const float e = 216.0 / 24389.0, k = 24389.0 / 27.0;
  vec3 f = mix((k * t + 16.0) / 116.0, pow(max(t, 0.0), vec3(1.0 / 3.0)), step(vec3(e), t));
  return vec3(116.0 * f.y - 16.0, 500.0 * (f.x - f.y), 200.0 * (f.y - f.z));
}
// CIEDE2000 (Sharma, Wu and Dalal 2005), kL = kC = kH = 1, as colour.delta_E(method="CIE 2000"), without
// hue angles where it can: the mean hue is the direction of the sum of the two hues' unit vectors, its
// multiples in T by angle addition, and ΔH' = 2√(C'1C'2) sin(Δh'/2) is √(C'1C'2) times the chord between the
// unit vectors, signed by their cross product: the same function by identities, and cheaper, since
// SwiftShader pays for every atan, sin and cos and for both sides of each branch. One atan is left, for Δθ's
// Gaussian in hue. (server/tests/test_page_browser.py checks the map against colour's.)
float deltaE00(vec3 l1, vec3 l2) {
  float cb = 0.5 * (length(l1.yz) + length(l2.yz));
  float cb2 = cb * cb, cb7 = cb2 * cb2 * cb2 * cb;
  float g = 0.5 * (1.0 - sqrt(cb7 / (cb7 + 6103515625.0)));
  vec2 p1 = vec2((1.0 + g) * l1.y, l1.z), p2 = vec2((1.0 + g) * l2.y, l2.z);
  float cp1 = length(p1), cp2 = length(p2);
  vec2 u1 = p1 / max(cp1, 1e-30), u2 = p2 / max(cp2, 1e-30);  // 0 for a grey
  // Opposite hues (cross product 0, sum 0): the standard's Δh' is +180° and h̄' = h'1 + 90° when h'1 is
  // the lower hue (in [0°, 180°)), else -180° and h'2 + 90°.
  float cross = u1.x * u2.y - u1.y * u2.x;
  float low = u1.y > 0.0 || (u1.y == 0.0 && u1.x > 0.0) ? 1.0 : -1.0;
  float dH = sqrt(cp1 * cp2) * (cross > 0.0 ? 1.0 : cross < 0.0 ? -1.0 : low) * length(u1 - u2);
  vec2 sum = u1 + u2;
  float n = length(sum);
  vec2 opposite = cp1 * cp2 > 0.0 ? low * vec2(-u1.y, u1.x) : vec2(1.0, 0.0);  // two greys: h̄' = 0
  vec2 h1 = n > 0.0 ? sum / n : opposite;  // (cos, sin) of the mean hue h̄'
  vec2 h2 = vec2(h1.x * h1.x - h1.y * h1.y, 2.0 * h1.x * h1.y);
  vec2 h3 = vec2(h1.x * h2.x - h1.y * h2.y, h1.y * h2.x + h1.x * h2.y);
  vec2 h4 = vec2(h2.x * h2.x - h2.y * h2.y, 2.0 * h2.x * h2.y);
  // cos(h̄ - 30°), cos(2h̄), cos(3h̄ + 6°), cos(4h̄ - 63°)
  float t = 1.0 - 0.17 * dot(h1, vec2(0.8660254037844387, 0.5)) + 0.24 * h2.x
          + 0.32 * dot(h3, vec2(0.9945218953682733, -0.10452846326765347))
          - 0.20 * dot(h4, vec2(0.45399049973954675, 0.8910065241883679));
  float hb = degrees(atan(h1.y, h1.x));
  hb += hb < 0.0 ? 360.0 : 0.0;
  float w = (hb - 275.0) / 25.0;
  float dTheta = 30.0 * exp(-w * w);
  float cbp = 0.5 * (cp1 + cp2);
  float cbp2 = cbp * cbp, cbp7 = cbp2 * cbp2 * cbp2 * cbp;
  float rc = 2.0 * sqrt(cbp7 / (cbp7 + 6103515625.0));
  float lb = 0.5 * (l1.x + l2.x);
  float l50 = (lb - 50.0) * (lb - 50.0);
  float sl = 1.0 + 0.015 * l50 / sqrt(20.0 + l50);
  float sc = 1.0 + 0.045 * cbp, sh = 1.0 + 0.015 * cbp * t;
  float rt = -sin(radians(2.0 * dTheta)) * rc;
  float x = (l2.x - l1.x) / sl, y = (cp2 - cp1) / sc, z = dH / sh;
  return sqrt(max(0.0, x * x + y * y + z * z + rt * y * z));
}
void main() {
  vec3 a = vMultiplyA * (vDivideA * fetch(uImageA)) * uGain;
  vec3 b = vMultiplyB * (vDivideB * fetch(uImageB)) * uGain;
  float de = deltaE00(lab(uToXYZ * a), lab(uToXYZ * b));
#if VALUES == 1
  outColor = vec4(de, 0.0, 0.0, 1.0);
#else
  float s = clamp(de / uTop, 0.0, 1.0);
  outColor = vec4(clamp(vec3(3.0 * s, 3.0 * s - 1.0, 3.0 * s - 2.0), 0.0, 1.0), 1.0);  // relight.example.heat
#endif
}
`;

// scene-linear Rec.709 -> XYZ (relight.spaces.working_space("lin_rec709").rgb_to_xyz), D65 as colour has it
const REC709_TO_XYZ = [
  [0.412390799266, 0.357584339384, 0.180480788402],
  [0.212639005872, 0.715168678768, 0.072192315361],
  [0.019330818716, 0.119194779795, 0.95053215225],
];
const D65 = [0.950455927052, 1.0, 1.08905775076];

// --- the service's half-float grids (relight_server/gpu_data.py) ---------------------------------------

export function parseGrid(buffer) {
  const view = new DataView(buffer);
  const magic = String.fromCharCode(...new Uint8Array(buffer, 0, 4));
  const size = view.getUint16(6, true);
  if (magic !== "RLGD" || view.getUint16(4, true) !== 1 || (size !== 2 && size !== 4)) {
    throw new Error(`not relight grid data (magic ${magic})`);
  }
  const [width, height, depth, channels] = [8, 12, 16, 20].map((o) => view.getUint32(o, true));
  const params = [0, 1, 2, 3, 4, 5].map((i) => view.getFloat32(24 + 4 * i, true));
  const count = width * height * depth * channels;
  const data = size === 2 ? new Uint16Array(buffer, 48, count) : new Float32Array(buffer, 48, count);
  return { width, height, depth, channels, half: size === 2, data, params };
}

// --- a panel's relight as the shader's uniforms ----------------------------------------------------------

export const IDENTITY = { mode: 0, matrix: [[1, 0, 0], [0, 1, 0], [0, 0, 1]] };

// Row-major 3x3 (as the service sends it) -> WebGL's column-major floats.
const columns = (m) => [0, 1, 2].flatMap((c) => [m[0][c], m[1][c], m[2][c]]);

function setRelight(gl, uniform, name, r) {
  const at = (field) => uniform(`${name}.${field}`);
  gl.uniform1i(at("mode"), r.mode);
  gl.uniformMatrix3fv(at("matrix"), false, columns(r.matrix || IDENTITY.matrix));
  if (r.mode !== 1) return;
  const k = [];
  for (let e = 0; e < 3; e += 1) for (let c = 0; c < 3; c += 1) k.push(...r.K[e][c]);
  gl.uniform3fv(at("K[0]"), k);
  gl.uniform1i(at("control"), r.control || 0);
  gl.uniform3fv(at("alpha"), r.alpha || [0, 0, 0]);
  gl.uniform1f(at("blend"), r.blend ?? 1);
  gl.uniform3fv(at("lightOld"), r.lightOld);
  gl.uniform3fv(at("lightNew"), r.lightNew);
  gl.uniformMatrix3fv(at("toWorking"), false, columns(r.toWorking));
  gl.uniformMatrix3fv(at("fromWorking"), false, columns(r.fromWorking));
  gl.uniform1f(at("threshold"), r.threshold);
}

// --- one canvas, one context ---------------------------------------------------------------------------

// A program; `defines` go after the fragment shader's #version line.
function compile(gl, vertex, fragment, defines = "") {
  fragment = fragment.replace("#version 300 es\n", `#version 300 es\n${defines}`);
  const program = gl.createProgram();
  for (const [type, source] of [[gl.VERTEX_SHADER, vertex], [gl.FRAGMENT_SHADER, fragment]]) {
    const shader = gl.createShader(type);
    gl.shaderSource(shader, source);
    gl.compileShader(shader);
    if (!gl.getShaderParameter(shader, gl.COMPILE_STATUS)) throw new Error("shader: " + gl.getShaderInfoLog(shader));
    gl.attachShader(program, shader);
  }
  gl.linkProgram(program);
  if (!gl.getProgramParameter(program, gl.LINK_STATUS)) throw new Error("program: " + gl.getProgramInfoLog(program));
  return program;
}

export class GPUView {
  // kind: "relight" (a panel, the wipe) or "delta" (the ΔE00 map)
  constructor(canvas, kind) {
    const gl = canvas.getContext("webgl2", { antialias: false, depth: false, preserveDrawingBuffer: true });
    if (!gl) throw new Error("this browser has no WebGL2: the page draws its panels on the GPU");
    this.canvas = canvas;
    this.gl = gl;
    this.kind = kind;
    this.floatTargets = !!gl.getExtension("EXT_color_buffer_float");
    gl.getExtension("OES_texture_float_linear");
    this.programs = new Map(); // variant -> {program, uniforms: name -> location}
    this.textures = new Map(); // name -> {texture, grid, target}; "name@": the image's copy at a view's size
    this.copies = 0; // copies made (the checks count them)
    this.vao = gl.createVertexArray();
    this.resample = true; // false: sample the proxy in every pass (the checks compare the two)
  }

  // A grid from the service as a texture: an image (RGB16F/RGB32F 2D) or a LUT (3D).
  setTexture(name, grid) {
    const gl = this.gl;
    const old = this.textures.get(name);
    if (old && old.grid === grid) return;
    if (old) gl.deleteTexture(old.texture);
    this._dropResampled(name);
    if (!grid) {
      this.textures.delete(name);
      return;
    }
    const texture = gl.createTexture();
    const target = grid.depth > 1 ? gl.TEXTURE_3D : gl.TEXTURE_2D;
    gl.bindTexture(target, texture);
    gl.pixelStorei(gl.UNPACK_ALIGNMENT, 1);
    const internal = grid.half ? gl.RGB16F : gl.RGB32F;
    const type = grid.half ? gl.HALF_FLOAT : gl.FLOAT;
    if (target === gl.TEXTURE_3D) {
      gl.texImage3D(target, 0, internal, grid.width, grid.height, grid.depth, 0, gl.RGB, type, grid.data);
      gl.texParameteri(target, gl.TEXTURE_WRAP_R, gl.CLAMP_TO_EDGE);
    } else {
      gl.texImage2D(target, 0, internal, grid.width, grid.height, 0, gl.RGB, type, grid.data);
    }
    const filter = grid.half || this.gl.getExtension("OES_texture_float_linear") ? gl.LINEAR : gl.NEAREST;
    gl.texParameteri(target, gl.TEXTURE_MIN_FILTER, filter);
    gl.texParameteri(target, gl.TEXTURE_MAG_FILTER, filter);
    gl.texParameteri(target, gl.TEXTURE_WRAP_S, gl.CLAMP_TO_EDGE);
    gl.texParameteri(target, gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE);
    this.textures.set(name, { texture, grid, target });
  }

  _use(kind, variant, exact) {
    const gl = this.gl;
    const key = `${kind}/${variant}/${exact}`;
    if (!this.programs.has(key)) {
      const delta = kind === "delta";
      const sources = { copy: [COPY_VERTEX, COPY_FRAGMENT], delta: [DELTA_VERTEX, DELTA_FRAGMENT] };
      const [vertex, fragment] = sources[kind] || [RELIGHT_VERTEX, RELIGHT_FRAGMENT];
      const name = delta ? "VALUES" : "DISPLAY";
      const defines = `#define ${name} ${variant}\n#define EXACT ${exact ? 1 : 0}\n`;
      this.programs.set(key, { program: compile(gl, vertex, fragment, defines), uniforms: new Map() });
    }
    ({ program: this.program, uniforms: this.uniforms } = this.programs.get(key));
    gl.useProgram(this.program);
  }

  // A uniform's location in the program in use, looked up once (a lookup every draw costs a bilinear pass,
  // with its many uniforms, a measurable part of a panel's time)
  _uniform(name) {
    let at = this.uniforms.get(name);
    if (at === undefined) this.uniforms.set(name, (at = this.gl.getUniformLocation(this.program, name)));
    return at;
  }

  _bind(unit, uniform, name) {
    const gl = this.gl;
    const t = this.textures.get(name);
    gl.activeTexture(gl.TEXTURE0 + unit);
    gl.bindTexture(t ? t.target : name === "lut" ? gl.TEXTURE_3D : gl.TEXTURE_2D, t ? t.texture : null);
    gl.uniform1i(this._uniform(uniform), unit);
  }

  // Draw `frame` into the canvas (width × height device pixels), or into a float target for a check.
  // frame: {relight, image, original, gain, display, split} or, for "delta": {a, b, imageA, imageB, gain, top}.
  // The wipe (`split`, a fraction of the width): the original left of it, the panel right, a white line.
  draw(frame, width, height, target = null) {
    const gl = this.gl;
    frame = this._atSize(frame, width, height);
    gl.bindFramebuffer(gl.FRAMEBUFFER, target);
    gl.viewport(0, 0, width, height);
    if (frame.split === undefined || frame.split === null) return this._pass(frame, width, height);
    const x = Math.min(Math.floor(frame.split * width), width - 1);
    gl.enable(gl.SCISSOR_TEST);
    gl.scissor(0, 0, x, height);
    this._pass({ ...frame, relight: IDENTITY, image: frame.original || frame.image }, width, height);
    gl.scissor(x + 1, 0, width - x - 1, height);
    this._pass(frame, width, height);
    gl.scissor(x, 0, 1, height);
    gl.clearColor(1, 1, 1, 1);
    gl.clear(gl.COLOR_BUFFER_BIT);
    gl.disable(gl.SCISSOR_TEST);
  }

  // The frame with each image replaced by its copy at the drawing's size, made once per image and size:
  // a texel fetch of a small texture instead of a filtered sample of the 2 MP proxy in every pass (on
  // SwiftShader most of a panel's cost). The same pixels: the copy stores, in RGBA32F, the very filtered
  // sample the pass would take, at the same coordinates. (Without EXT_color_buffer_float: no copies.)
  _atSize(frame, width, height) {
    if (!this.floatTargets || !this.resample) return frame;
    const keys = this.kind === "delta" ? ["imageA", "imageB"] : ["image", "original"];
    const out = { ...frame };
    for (const key of keys) {
      const t = frame[key] && this.textures.get(frame[key]);
      if (!t || t.target !== this.gl.TEXTURE_2D) continue;
      if (t.grid.width !== width || t.grid.height !== height) out[key] = this._resampled(frame[key], width, height);
      else this._dropResampled(frame[key]); // drawn at its own size: no copy kept
    }
    return out;
  }

  _resampled(name, width, height) {
    const gl = this.gl;
    const key = `${name}@`;
    const old = this.textures.get(key);
    if (old && old.grid.width === width && old.grid.height === height) return key;
    this._dropResampled(name);
    const { texture, fbo } = this.target(gl.RGBA32F, width, height);
    for (const p of [gl.TEXTURE_MIN_FILTER, gl.TEXTURE_MAG_FILTER]) gl.texParameteri(gl.TEXTURE_2D, p, gl.NEAREST);
    gl.viewport(0, 0, width, height);
    this._use("copy", 0, false);
    gl.bindVertexArray(this.vao);
    this._bind(0, "uImage", name);
    gl.drawArrays(gl.TRIANGLES, 0, 3);
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    gl.deleteFramebuffer(fbo);
    this.textures.set(key, { texture, grid: { width, height }, target: gl.TEXTURE_2D });
    this.copies += 1;
    return key;
  }

  isCopy(name) {
    return name.endsWith("@");
  }

  _dropResampled(name) {
    const t = this.textures.get(`${name}@`);
    if (t) this.gl.deleteTexture(t.texture);
    this.textures.delete(`${name}@`);
  }

  _pass(frame, width, height) {
    const kind = this.kind;
    const gl = this.gl;
    const lut = this.textures.get("lut");
    const display = frame.display === "lut" && !lut ? "srgb" : frame.display;
    const images = (kind === "delta" ? [frame.imageA, frame.imageB] : [frame.image]).map((n) => this.textures.get(n));
    const exact = images.every((t) => t && t.grid.width === width && t.grid.height === height);
    this._use(kind, kind === "delta" ? (frame.values ? 1 : 0) : { linear: 0, srgb: 1, lut: 2 }[display], exact);
    gl.bindVertexArray(this.vao);
    const u = (name) => this._uniform(name);
    gl.uniform1f(u("uGain"), frame.gain);
    if (kind === "delta") {
      setRelight(gl, u, "uRelightA", frame.a);
      setRelight(gl, u, "uRelightB", frame.b);
      this._bind(0, "uImageA", frame.imageA);
      this._bind(1, "uImageB", frame.imageB);
      gl.uniform1f(u("uTop"), frame.top);
      gl.uniformMatrix3fv(u("uToXYZ"), false, columns(REC709_TO_XYZ));
      gl.uniform3fv(u("uWhite"), D65);
    } else {
      setRelight(gl, u, "uRelight", frame.relight);
      this._bind(0, "uImage", frame.image);
      this._bind(2, "uLut", "lut");
      gl.uniform2f(u("uShaper"), lut ? lut.grid.params[0] : 0, lut ? lut.grid.params[1] : 1);
    }
    gl.drawArrays(gl.TRIANGLES, 0, 3);
  }

  // A texture of `internal` format, width × height, bound as the framebuffer's colour: {texture, fbo}.
  target(internal, width, height) {
    const gl = this.gl;
    const texture = gl.createTexture();
    gl.bindTexture(gl.TEXTURE_2D, texture);
    gl.texStorage2D(gl.TEXTURE_2D, 1, internal, width, height);
    const fbo = gl.createFramebuffer();
    gl.bindFramebuffer(gl.FRAMEBUFFER, fbo);
    gl.framebufferTexture2D(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0, gl.TEXTURE_2D, texture, 0);
    return { texture, fbo };
  }

  // The frame drawn into an RGBA32F target of width × height and read back: Float32Array, top row first.
  read(frame, width, height) {
    const gl = this.gl;
    if (!this.floatTargets) throw new Error("EXT_color_buffer_float is missing: no float target to read");
    const { texture, fbo } = this.target(gl.RGBA32F, width, height);
    this.draw(frame, width, height, fbo);
    const out = new Float32Array(width * height * 4);
    gl.readPixels(0, 0, width, height, gl.RGBA, gl.FLOAT, out);
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    gl.deleteFramebuffer(fbo);
    gl.deleteTexture(texture);
    const rows = new Float32Array(out.length); // readPixels gives the bottom row first
    const stride = width * 4;
    for (let y = 0; y < height; y += 1) {
      rows.set(out.subarray((height - 1 - y) * stride, (height - y) * stride), y * stride);
    }
    return rows;
  }

  // Wait for the GPU to finish this context's work: a one-pixel read (Chromium's gl.finish() only flushes).
  finish() {
    this.gl.readPixels(0, 0, 1, 1, this.gl.RGBA, this.gl.UNSIGNED_BYTE, this.pixel || (this.pixel = new Uint8Array(4)));
  }
}

// --- sizes ---------------------------------------------------------------------------------------------

function fitted(grid, box) {
  const scale = Math.min(1, box[0] / grid.width, box[1] / grid.height);
  return [Math.max(1, Math.round(grid.width * scale)), Math.max(1, Math.round(grid.height * scale))];
}

function deviceBox(canvas) {
  const dpr = window.devicePixelRatio || 1;
  const rect = canvas.getBoundingClientRect();
  return [Math.max(1, Math.round(rect.width * dpr)), Math.max(1, Math.round(rect.height * dpr))];
}

// A canvas's drawing size: the proxy's own when it is at most 10 % over the canvas's box (the proxy is
// fetched at the largest view's box, rounded up: no resampling there), else fitted to the box.
export function canvasSize(canvas, grid) {
  const [w, h] = fitted(grid, deviceBox(canvas).map((v) => v * 1.1));
  if (canvas.width !== w || canvas.height !== h) {
    canvas.width = w;
    canvas.height = h;
  }
  return [w, h];
}
