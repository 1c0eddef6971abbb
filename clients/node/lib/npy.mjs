// Read and write NumPy .npy files (version 1.0 / 2.0, little-endian float32 / float64, C order): the noise
// a Python caller saves with np.save, so both languages plan under the same draws.
import { readFileSync, writeFileSync } from "node:fs";

const MAGIC = "\x93NUMPY";

export function readNpy(path) {
  const buf = readFileSync(path);
  if (buf.toString("latin1", 0, 6) !== MAGIC) throw new Error(`${path}: not a .npy file`);
  const major = buf[6];
  const headerLen = major === 1 ? buf.readUInt16LE(8) : buf.readUInt32LE(8);
  const start = major === 1 ? 10 : 12;
  const header = buf.toString("latin1", start, start + headerLen);
  const descr = /'descr':\s*'([^']+)'/.exec(header)?.[1];
  const fortran = /'fortran_order':\s*(True|False)/.exec(header)?.[1];
  const shapeText = /'shape':\s*\(([^)]*)\)/.exec(header)?.[1];
  if (!descr || !fortran || shapeText === undefined) throw new Error(`${path}: unreadable .npy header ${header}`);
  if (fortran === "True") throw new Error(`${path}: Fortran-ordered arrays are not supported`);
  const shape = shapeText.split(",").map((s) => s.trim()).filter(Boolean).map(Number);
  const count = shape.reduce((a, b) => a * b, 1);
  const offset = start + headerLen;
  const bytes = buf.subarray(offset);
  let data;
  if (descr === "<f4") {
    data = new Float32Array(count);
    for (let i = 0; i < count; i++) data[i] = bytes.readFloatLE(4 * i);
  } else if (descr === "<f8") {
    data = new Float32Array(count);
    for (let i = 0; i < count; i++) data[i] = bytes.readDoubleLE(8 * i);
  } else {
    throw new Error(`${path}: dtype ${descr} is not supported (float32 or float64, little-endian)`);
  }
  return { data, shape };
}

export function writeNpyFloat32(path, data, shape) {
  let header = `{'descr': '<f4', 'fortran_order': False, 'shape': (${shape.join(", ")}${shape.length === 1 ? "," : ""}), }`;
  const pad = 64 - ((10 + header.length + 1) % 64);
  header = header + " ".repeat(pad % 64) + "\n";
  const head = Buffer.alloc(10);
  head.write(MAGIC, 0, "latin1");
  head[6] = 1;
  head[7] = 0;
  head.writeUInt16LE(header.length, 8);
  const body = Buffer.alloc(4 * data.length);
  for (let i = 0; i < data.length; i++) body.writeFloatLE(data[i], 4 * i);
  writeFileSync(path, Buffer.concat([head, Buffer.from(header, "latin1"), body]));
}
