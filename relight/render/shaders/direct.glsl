#version 330
// Direct lighting from one parallelogram area light with ray-cast shadows (paper fig. 4).
// METHOD: 0 classical, 1 bilinear, 2 spectral (n bands from the `spectra` texture).

#if defined VERTEX_SHADER
uniform mat4 mvp;
in vec3 in_pos;
in vec3 in_normal;
in float in_material;
in float in_emission;
out vec3 v_pos;
out vec3 v_normal;
flat out int v_material;
flat out float v_emission;

void main() {
    gl_Position = mvp * vec4(in_pos, 1.0);
    v_pos = in_pos;
    v_normal = in_normal;
    v_material = int(in_material + 0.5);
    v_emission = in_emission;
}

#elif defined FRAGMENT_SHADER
#include "reflect"
#include "shadow"
#define MAX_MATERIALS 16
#define MAX_BANDS 76
uniform vec3 rho_rgb[MAX_MATERIALS];  // reflectance RGB (under D65)
uniform vec3 light_rgb;               // emitted radiance RGB
uniform sampler2D spectra;            // (band, material): band-mean reflectance
uniform vec3 band_rgb[MAX_BANDS];     // band-mean light radiance times the band's RGB weight
uniform int n_bands;
uniform vec3 light_p0;
uniform vec3 light_u;
uniform vec3 light_v;
uniform int light_samples;            // per side: light_samples^2 stratified points
uniform float epsilon;                // offset of shadow-ray origins, in scene units
in vec3 v_pos;
in vec3 v_normal;
flat in int v_material;
flat in float v_emission;
layout(location = 0) out vec4 f_colour;
layout(location = 1) out vec4 f_geometry;  // (G, material, emission, 1)

// G = (1/π) ∫_light cosθ cosθ' V / r² dA: irradiance per unit emitted radiance, over π.
float geometry_term(vec3 x, vec3 n) {
    vec3 ln = normalize(cross(light_u, light_v));
    float dA = length(cross(light_u, light_v)) / float(light_samples * light_samples);
    vec3 o = x + epsilon * n;
    float g = 0.0;
    for (int i = 0; i < light_samples; i++) {
        for (int j = 0; j < light_samples; j++) {
            vec3 s = light_p0 + (float(i) + 0.5) / float(light_samples) * light_u
                              + (float(j) + 0.5) / float(light_samples) * light_v;
            vec3 d = s - o;
            float r2 = dot(d, d);
            vec3 w = d * inversesqrt(r2);
            float c = max(dot(n, w), 0.0) * max(dot(ln, -w), 0.0);
            if (c > 0.0 && !blocked(o, d)) g += c / r2;
        }
    }
    return g * dA / 3.14159265358979;
}

void main() {
    vec3 n = normalize(v_normal);
    float g = geometry_term(v_pos, n);
    vec3 c;
#if METHOD == 2
    c = vec3(0.0);
    for (int b = 0; b < n_bands; b++) c += texelFetch(spectra, ivec2(b, v_material), 0).r * band_rgb[b];
    c *= g;
#elif METHOD == 1
    c = bilinear(rho_rgb[v_material], g * light_rgb);
#else
    c = classical(rho_rgb[v_material], g * light_rgb);
#endif
    if (v_emission > 0.0) c += light_rgb;  // light_rgb is already the emitted radiance
    f_colour = vec4(c, 1.0);
    f_geometry = vec4(g, float(v_material), v_emission, 1.0);
}
#endif
