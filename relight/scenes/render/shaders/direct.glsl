#version 330
// Direct lighting from one parallelogram area light with ray-cast shadows (paper fig. 4).
// METHOD: 0 classical, 1 bilinear (RGB materials), 2 a linear model of k coefficients (operators texture);
// DIAGONAL: the operators are diagonal (k values per material) rather than k x k.

#if defined VERTEX_SHADER
uniform mat4 mvp;
in vec3 in_pos;
in vec3 in_normal;
in float in_material;
in float in_emission;
in float in_surface;
out vec3 v_pos;
out vec3 v_normal;
flat out int v_material;
flat out float v_emission;
flat out float v_surface;

void main() {
    gl_Position = mvp * vec4(in_pos, 1.0);
    v_pos = in_pos;
    v_normal = in_normal;
    v_material = int(in_material + 0.5);
    v_emission = in_emission;
    v_surface = in_surface;
}

#elif defined FRAGMENT_SHADER
#include "reflect"
#include "shadow"
#define MAX_MATERIALS 16
#define MAX_K 76
#define PI 3.14159265358979
uniform vec3 rho_rgb[MAX_MATERIALS];  // METHOD 0, 1: reflectance RGB (under D65)
uniform vec3 light_rgb;               // METHOD 0, 1: the light's RGB per unit emission
uniform sampler2D operators;          // METHOD 2: row m is material m's operator (k or k*k values, row-major)
uniform float emit[MAX_K];            // METHOD 2: the light's coefficients per unit emission
uniform vec3 to_rgb[MAX_K];           // METHOD 2: RGB of each coefficient
uniform int k;
uniform float radiance;               // the light's emission factor
uniform vec3 light_p0;
uniform vec3 light_u;
uniform vec3 light_v;
uniform int light_samples;            // per side: light_samples^2 stratified points for the shadows
uniform float epsilon;                // offset of shadow-ray origins, in scene units
in vec3 v_pos;
in vec3 v_normal;
flat in int v_material;
flat in float v_emission;
flat in float v_surface;
layout(location = 0) out vec4 f_colour;
layout(location = 1) out vec4 f_geometry;  // (G, material, emission, surface + 1)

// The unoccluded G from x: Lambert's contour integral over the light clipped to the half-space in front
// of x's plane (a light cut by that plane is only partly seen). Zero when x is behind the light.
float unoccluded(vec3 x, vec3 n, out vec3 centre) {
    vec3 ln = cross(light_u, light_v);
    centre = light_p0 + 0.5 * (light_u + light_v);
    if (dot(ln, light_p0 - x) >= 0.0) return 0.0;  // the light faces away from x (it emits along ln)
    vec3 p[4] = vec3[4](light_p0, light_p0 + light_u, light_p0 + light_u + light_v, light_p0 + light_v);
    vec3 q[5];
    int m = 0;
    for (int i = 0; i < 4; i++) {
        vec3 a = p[i], b = p[(i + 1) % 4];
        float da = dot(a - x, n), db = dot(b - x, n);
        if (da > 0.0) { q[m] = a; m++; }
        if ((da > 0.0) != (db > 0.0)) { q[m] = a + (b - a) * (da / (da - db)); m++; }
    }
    if (m < 3) return 0.0;
    float s = 0.0;
    centre = vec3(0.0);
    for (int i = 0; i < m; i++) {
        vec3 a = normalize(q[i] - x), b = normalize(q[(i + 1) % m] - x);
        vec3 c = cross(a, b);
        float l = length(c);
        if (l > 1e-12) s += atan(l, dot(a, b)) * dot(c, n) / l;
        centre += q[i] / float(m);
    }
    return max(-s / (2.0 * PI), 0.0);  // counter-clockwise seen from in front of the light: a negative sum
}

// G = (1/π) ∫_light cosθ cosθ' V / r² dA: the unoccluded G times the cosine-weighted visible share of
// light_samples² stratified points; shadow rays start at x + ε n, the integrand at x itself.
float geometry_term(vec3 x, vec3 n) {
    vec3 centre;
    float g0 = unoccluded(x, n, centre);
    if (g0 <= 0.0 || n_occluders == 0) return g0;
    vec3 ln = normalize(cross(light_u, light_v));
    vec3 o = x + epsilon * n;
    float seen = 0.0, total = 0.0;
    for (int i = 0; i < light_samples; i++) {
        for (int j = 0; j < light_samples; j++) {
            vec3 s = light_p0 + (float(i) + 0.5) / float(light_samples) * light_u
                              + (float(j) + 0.5) / float(light_samples) * light_v;
            vec3 d = s - x;
            float r2 = dot(d, d);
            vec3 w = d * inversesqrt(r2);
            float c = max(dot(n, w), 0.0) * max(dot(ln, -w), 0.0) / r2;
            if (c > 0.0) {
                total += c;
                if (!blocked(o, s - o)) seen += c;
            }
        }
    }
    if (total == 0.0) return blocked(o, centre - o) ? 0.0 : g0;  // only a sliver in front: its centre decides
    return g0 * seen / total;
}

vec3 reflected(int material, float g) {
#if METHOD == 2
    vec3 c = vec3(0.0);
    for (int i = 0; i < k; i++) {
#if DIAGONAL
        float ci = texelFetch(operators, ivec2(i, material), 0).r * emit[i];
#else
        float ci = 0.0;
        for (int j = 0; j < k; j++) ci += texelFetch(operators, ivec2(i * k + j, material), 0).r * emit[j];
#endif
        c += ci * to_rgb[i];
    }
    return g * radiance * c;
#elif METHOD == 1
    return bilinear(rho_rgb[material], g * radiance * light_rgb);
#else
    return classical(rho_rgb[material], g * radiance * light_rgb);
#endif
}

vec3 emitted() {
#if METHOD == 2
    vec3 c = vec3(0.0);
    for (int i = 0; i < k; i++) c += emit[i] * to_rgb[i];
    return radiance * c;
#else
    return radiance * light_rgb;
#endif
}

void main() {
    vec3 n = normalize(v_normal);
    float g = geometry_term(v_pos, n);
    vec3 c = reflected(v_material, g);
    if (v_emission > 0.0) c += emitted();
    f_colour = vec4(c, 1.0);
    f_geometry = vec4(g, float(v_material), v_emission, v_surface + 1.0);
}
#endif
