A::
  x: &a [1, 2e5e+3, "@", IIIIIIIIIIIIIIIIIIIIIIIIIIIIIIIIIIIIIIIIIIIIIIIII~, {k: v}]
  y: *a
B:
  z: !!str 005
  w: 0x1F
