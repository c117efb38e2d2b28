// Shadow-map pass: depth only, no colour output.
precision mediump float;

void main() {
}
