#version 330
// Item buffer for hemicube form factors: each fragment stores its patch index + 1 (0: nothing or a back face).

#if defined VERTEX_SHADER
uniform mat4 mvp;
in vec3 in_pos;
in float in_id;
flat out float v_id;

void main() {
    gl_Position = mvp * vec4(in_pos, 1.0);
    v_id = in_id;
}

#elif defined FRAGMENT_SHADER
flat in float v_id;
out float f_id;

void main() {
    f_id = gl_FrontFacing ? v_id : 0.0;  // a back face hides what is behind it but receives nothing
}
#endif
