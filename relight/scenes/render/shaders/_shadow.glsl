// Shadow rays against the scene's occluding parallelograms (p0, edges u and v).
#define MAX_OCCLUDERS 32
uniform vec3 occ_p0[MAX_OCCLUDERS];
uniform vec3 occ_u[MAX_OCCLUDERS];
uniform vec3 occ_v[MAX_OCCLUDERS];
uniform int n_occluders;

// True if the open segment o -> o + d crosses an occluder.
bool blocked(vec3 o, vec3 d) {
    for (int i = 0; i < n_occluders; i++) {
        vec3 u = occ_u[i], v = occ_v[i];
        vec3 nq = cross(u, v);
        float denom = dot(nq, d);
        if (abs(denom) < 1e-12) continue;
        float t = dot(nq, occ_p0[i] - o) / denom;
        if (t <= 1e-4 || t >= 1.0 - 1e-4) continue;
        vec3 x = o + t * d - occ_p0[i];
        float uu = dot(u, u), uv = dot(u, v), vv = dot(v, v), xu = dot(x, u), xv = dot(x, v);
        float det = uu * vv - uv * uv;
        float a = (vv * xu - uv * xv) / det, b = (uu * xv - uv * xu) / det;
        if (a >= 0.0 && a <= 1.0 && b >= 0.0 && b <= 1.0) return true;
    }
    return false;
}
