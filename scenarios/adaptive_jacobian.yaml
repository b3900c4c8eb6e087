# Section V under the adaptive-Jacobian baseline (Cheah, Liu and Slotine 2006;
# drake_anc/baselines/adaptive_jacobian.py), its gains under baselines: in the
# defaults; the comparison of "Fair comparison" in the README.
name: adaptive_jacobian
controller:
  kind: adaptive_jacobian
