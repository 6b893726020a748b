#!/usr/bin/env python3
"""Writes the tiny hand-made fuzz seeds next to this script (no numpy needed)."""
import os, struct

here = os.path.dirname(os.path.abspath(__file__))


def npy(major, header, payload):
    h = header.encode('utf8')
    prefix = 10 if major == 1 else 12
    pad = (-(prefix + len(h) + 1)) % 64
    h += b' ' * pad + b'\n'
    size = struct.pack('<H' if major == 1 else '<I', len(h))
    return b'\x93NUMPY' + bytes([major, 0]) + size + h + payload


npys = {
    'f4_v1.npy': npy(1, "{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }", struct.pack('<6f', *range(6))),
    'i2_be_fortran.npy': npy(1, "{'descr': '>i2', 'fortran_order': True, 'shape': (2, 2), }", struct.pack('>4h', 1, -2, 3, 4)),
    'b1_v2.npy': npy(2, "{'shape': (3,), 'descr': '|b1', 'fortran_order': False}", b'\x01\x00\x01'),
    'f8_scalar_v3.npy': npy(3, "{'descr': '<f8', 'fortran_order': False, 'shape': (), }", struct.pack('<d', 2.5)),
    'u8_empty.npy': npy(1, "{'descr': '<u8', 'fortran_order': False, 'shape': (0, 4), }", b''),
    'f2.npy': npy(1, "{'descr': '<f2', 'fortran_order': False, 'shape': (2L,), }", struct.pack('<2H', 0x3c00, 0xc000)),
}

vertex = "element vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
face = "element face 2\nproperty list uchar int vertex_indices\n"
verts = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)]
ascii_ply = ("ply\nformat ascii 1.0\ncomment seed\n" + vertex + face + "end_header\n" +
             "".join("%g %g %g\n" % v for v in verts) + "3 0 1 2\n4 0 1 2 3\n").encode()
le = ("ply\nformat binary_little_endian 1.0\n" + vertex + face + "end_header\n").encode()
le += b''.join(struct.pack('<3f', *v) for v in verts)
le += struct.pack('<B3i', 3, 0, 1, 2) + struct.pack('<B4i', 4, 0, 1, 2, 3)
be = ("ply\nformat binary_big_endian 1.0\nelement vertex 3\nproperty double x\nproperty uchar red\n"
      "property double y\nproperty double z\nelement face 1\nproperty int flags\n"
      "property list ushort uint vertex_index\nelement edge 1\nproperty list uchar float w\nend_header\n").encode()
be += b''.join(struct.pack('>dBdd', v[0], 7, v[1], v[2]) for v in verts[:3])
be += struct.pack('>iH3I', -1, 3, 2, 1, 0) + struct.pack('>Bf', 1, 0.5)
obj = b"# seed\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nf 1/1 2/1 3/1\nf -4//1 -3//1 -2//1 -1//1\n"
plys = {'ascii.ply': ascii_ply, 'binary_le.ply': le, 'binary_be.ply': be, 'quad.obj': obj}

for sub, files in (('npy', npys), ('ply', plys)):
    os.makedirs(os.path.join(here, sub), exist_ok=True)
    for name, data in files.items():
        with open(os.path.join(here, sub, name), 'wb') as f:
            f.write(data)
