// The `relight apply` line for what is on screen: the same parameter strings the page sends the service.

// One POSIX shell word: left bare when it holds only safe characters, else single-quoted.
export function shellWord(text) {
  const s = String(text);
  if (/^[A-Za-z0-9_.,:/=+@%-]+$/.test(s)) return s;
  return "'" + s.replace(/'/g, "'\\''") + "'";
}

// A number as the page sends it: at most 6 significant digits, no trailing zeros ("0.5", "1", "0.315").
export function numberText(value) {
  return String(Number(Number(value).toPrecision(6)));
}

// `relight apply INPUT -o OUTPUT --from ... --to ...` for one panel's relight parameters (the
// /v1/relight query: from, to, space, method, input_space, coefficients, alpha, blend).
export function applyCommand(input, output, params) {
  const path = (name) => (String(name).startsWith("-") ? "./" + name : name); // never read as an option
  const words = ["relight", "apply", path(input), "-o", path(output), "--from", params.from, "--to", params.to];
  const flags = [
    ["space", "--space"],
    ["method", "--method"],
    ["input_space", "--input-space"],
    ["coefficients", "--coefficients"],
    ["alpha", "--alpha"],
    ["blend", "--blend"],
  ];
  for (const [name, flag] of flags) {
    if (params[name] !== undefined && params[name] !== null && params[name] !== "") words.push(flag, params[name]);
  }
  return words.map(shellWord).join(" ");
}

// The output name beside the input: "shot.exr" -> "shot_relit.exr" (the service answers EXR).
export function relitName(input) {
  const stem = String(input).replace(/\.[^./]*$/, "");
  return (stem || "image") + "_relit.exr";
}
