S:
  a: yes
  b: 1:30
  c: .inf
  d: 1e-3
  e: >
    folded
    text
