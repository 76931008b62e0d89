# The closed-loop runs committed under artifacts/<case>/sim/<name>/ and read by REPORT.md
# (make artifacts; rules from `pipeline.py deps`). Starts the thesis uses but our feasible sets
# exclude exit 3 by design (reported in their metrics.json); those runs accept status 3.
runs:
  appendix_b/kfb_point: --controller kfb --task point --seconds 80
  appendix_b/k1_point: --controller k1 --task point
  appendix_b/k1_point_inside: --controller k1 --task point --start 0.4,0.16,0.08,-0.08,0.5,0
  appendix_b/k1_point_5m: --controller k1 --task point --start 5,5,0.1,0,0,0
  appendix_b/k1_circle: --controller k1 --task circle
  appendix_b/k2_point: --controller k2 --task point
  appendix_b/k2_point_inside: --controller k2 --task point --start 2.5,2.5,0.05,0,0.25,0
  appendix_b_long/k2_point: --controller k2 --task point
  appendix_b_long/k2_circle: --controller k2 --task circle
  appendix_b_long/k2_circle_inside: --controller k2 --task circle --start 3.5,3.5,0.2,0.3,0.5,0
  appendix_b_5m/k2_point: --controller k2 --task point
  appendix_b_5m/k2_circle: --controller k2 --task circle
  appendix_b_literal/k2_point: --controller k2 --task point
  appendix_b_literal/k2_circle: --controller k2 --task circle
  # issue 12: the same runs with the NMPC solved by the compiled C runtime (READINGS N1-N8)
  appendix_b/k1_point_inside_c: --controller k1 --task point --start 0.4,0.16,0.08,-0.08,0.5,0 --runtime c
  appendix_b/k1_circle_c: --controller k1 --task circle --runtime c
  appendix_b_long/k2_point_c: --controller k2 --task point --runtime c
  appendix_b_long/k2_circle_inside_c: --controller k2 --task circle --start 3.5,3.5,0.2,0.3,0.5,0 --runtime c
