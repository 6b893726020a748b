A:
  x: &a [1, 2.5e+3, "q", ~, {k: v}]
  y: *a
B:
  z: !!str 010
  w: 0x1F
