// The reflection step (paper eq. 8): classical component-wise product, or the bilinear a ⊗ b of eq. 3,
// (a ⊗ b) = (a_r K_r + a_g K_g + a_b K_b) b, with K_e uploaded column-major (rows c, columns d).
uniform mat3 K_r;
uniform mat3 K_g;
uniform mat3 K_b;

vec3 classical(vec3 a, vec3 b) {
    return a * b;
}

vec3 bilinear(vec3 a, vec3 b) {
    return (a.r * K_r + a.g * K_g + a.b * K_b) * b;
}
