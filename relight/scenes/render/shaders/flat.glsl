#version 330
// Draws patches with one colour each (a radiosity solution seen from the camera).

#if defined VERTEX_SHADER
uniform mat4 mvp;
in vec3 in_pos;
in vec3 in_colour;
flat out vec3 v_colour;

void main() {
    gl_Position = mvp * vec4(in_pos, 1.0);
    v_colour = in_colour;
}

#elif defined FRAGMENT_SHADER
flat in vec3 v_colour;
out vec4 f_colour;

void main() {
    f_colour = vec4(v_colour, 1.0);
}
#endif
