// The bilinear relight's matrix on the CPU, for the text the page shows beside the panels (the panels
// themselves are drawn by the same operators in gpu.js's shader): the transfer control of section 6 on
// the 27 coefficients, ⊘ by the old light with relight.operators' regularisation, ⊗ by the new one.

const mul = (a, b) => a.map((row) => [0, 1, 2].map((j) => row[0] * b[0][j] + row[1] * b[1][j] + row[2] * b[2][j]));
const transpose = (m) => [0, 1, 2].map((i) => [m[0][i], m[1][i], m[2][i]]);

function det(m) {
  return (
    m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) -
    m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0]) +
    m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
  );
}

function inverse(m) {
  const d = det(m);
  const c = (i, j) => {
    const r = [0, 1, 2].filter((x) => x !== i);
    const k = [0, 1, 2].filter((x) => x !== j);
    return ((i + j) % 2 ? -1 : 1) * (m[r[0]][k[0]] * m[r[1]][k[1]] - m[r[0]][k[1]] * m[r[1]][k[0]]);
  };
  return [0, 1, 2].map((i) => [0, 1, 2].map((j) => c(j, i) / d));
}

// K (K[e][c][d] = k^c_{e,d}) with the page's control: {control: 0} as it is, 1 with α, 2 with the blend.
export function controlled(K, { control, alpha, blend }) {
  const k = K.map((ke) => ke.map((row) => row.slice()));
  if (!control) return k;
  for (let i = 0; i < 3; i += 1) {
    const kii = K[i][i][i];
    const a = control === 1 ? alpha[i] : blend * (1 - kii);
    const beta = control === 2 ? blend : a !== 0 ? a / (1 - kii) : 0;
    for (let e = 0; e < 3; e += 1) k[e][i] = k[e][i].map((v) => v * beta);
    k[i][i][i] = 1 - a;
  }
  return k;
}

// The reason the service would refuse this α (relight.coefficients.Coefficients.with_transfer), or "".
export function transferProblem(control, plan) {
  if (!plan || !plan.K || control.control !== 1) return "";
  for (let i = 0; i < 3; i += 1) {
    if (control.alpha[i] !== 0 && Math.abs(1 - plan.K[i][i][i]) < 1e-12) {
      const c = "rgb"[i];
      return (
        `Bad parameter: channel ${c} has no transfer to scale (k^${c}_{${c},${c}} = 1); ` +
        "start from coefficients with a transfer, not classical ones"
      );
    }
  }
  return "";
}

// sum_e a_e K_e, rows c and columns d (eq. 7)
const operatorMatrix = (a, k) =>
  [0, 1, 2].map((c) => [0, 1, 2].map((d) => a[0] * k[0][c][d] + a[1] * k[1][c][d] + a[2] * k[2][c][d]));

function divisionMatrix(a, k, threshold) {
  const m = operatorMatrix(a, k);
  const norm2 = m.flat().reduce((s, v) => s + v * v, 0);
  if (norm2 === 0) return [[0, 0, 0], [0, 0, 0], [0, 0, 0]];
  if ((Math.sqrt(27) * Math.abs(det(m))) / norm2 ** 1.5 >= threshold) return inverse(m);
  const mu2 = (threshold * threshold * norm2) / 3;
  const normal = mul(transpose(m), m).map((row, i) => row.map((v, j) => v + (i === j ? mu2 : 0)));
  return mul(inverse(normal), transpose(m));
}

// The bilinear relight (c ⊘ old) ⊗ new as one working-space matrix, from a /v1/plan answer.
export function bilinearMatrix(plan, control) {
  const k = controlled(plan.K, control);
  return mul(operatorMatrix(plan.to.rgb, k), divisionMatrix(plan.from.rgb, k, plan.threshold));
}
