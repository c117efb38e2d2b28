// Instanced unit placement: every unit of a draw call shares one mesh; per instance one vec4
// (x, z, yaw, animation U). Rigid units use x, z and yaw; the skinning issue's units read their pose
// from animation textures at U (the talk's "one float per instance"), so no mesh is uploaded per frame.
highp vec3 placeUnit(highp vec3 p, highp vec4 inst) {
    highp float c = cos(inst.z);
    highp float s = sin(inst.z);
    return vec3(c * p.x + s * p.z, p.y, c * p.z - s * p.x) + vec3(inst.x, 0.0, inst.y);
}

mediump vec3 rotateUnit(mediump vec3 n, highp vec4 inst) {
    mediump float c = cos(inst.z);
    mediump float s = sin(inst.z);
    return vec3(c * n.x + s * n.z, n.y, c * n.z - s * n.x);
}
