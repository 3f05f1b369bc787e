# The fuzzy controller of the support module (protocol §6, paper §5.3), read by
# torch_garl.rules.advice.load_fuzzy_config and used by FuzzyController / make_advice.
#
# Zero-order Sugeno: a rule fires with the minimum of its antecedents' memberships (a variable a
# rule does not name counts as 1); ANG_SPEED = sum(w_k * out_k) / sum(w_k) over the rules.
# A term is a trapezoid [a, b, c, d] (0 below a, 1 on [b, c], 0 above d) or a triangle [a, b, c];
# a == b (c == d) is a vertical edge, so [-10, -10, c, d] is a left shoulder.
#
# It is deliberately modest (paper §5.3: "not able to make the robot move properly at the required
# velocity"): gains of 12-30 deg/s, and the front rule is averaged with the wall rules, so it turns
# late at concave corners and is misled where the wall has gaps. advice1 = 1.0 x, advice2 = 1.7 x.
description: right-wall following at D* = 0.5 m and 0.1524 m/s (Rodriguez et al. 2007, Fig. 4)
target: 0.5        # D* (m), measured from the sonar ring like the reward's d_right (= sonar 12 on a parallel wall)
no_echo: 2.5       # m; sonar 11 or 13 reading this or more: no wall line (fallback: nearest right echo, angle 0)
cone_deg: 25.0     # sonar beam width (protocol §1), used to place the echo points of sonars 11 and 13

inputs:
  incr_threshold:  # m: d_lat - D*; < 0 too close, > 0 too far
    close: [-10.0, -10.0, -0.15, -0.03]
    ok:    [-0.15, 0.0, 0.15]
    far:   [0.03, 0.15, 10.0, 10.0]
  angle:           # deg: wall direction relative to the heading; > 0 heading towards the wall
    away:     [-180.0, -180.0, -15.0, -3.0]
    parallel: [-15.0, 0.0, 15.0]
    towards:  [3.0, 15.0, 180.0, 180.0]
  dist_front:      # m: min(sonar 15, 0, 1); beside a wall at D* sonar 15 alone reads about 1.1 m
    near: [0.0, 0.0, 0.5, 1.0]
    free: [0.5, 1.0, 10.0, 10.0]

output:            # ANG_SPEED (deg/s); > 0 counter-clockwise (turn left, away from the right wall)
  left_fast: 30.0
  left: 12.0
  zero: 0.0
  right: -12.0
  right_fast: -25.0

rules:
  # a wall ahead (concave corner): turn left, whatever the lateral wall says
  - {if: {dist_front: near}, then: left_fast}
  # too close
  - {if: {dist_front: free, incr_threshold: close, angle: towards}, then: left_fast}
  - {if: {dist_front: free, incr_threshold: close, angle: parallel}, then: left}
  - {if: {dist_front: free, incr_threshold: close, angle: away}, then: zero}
  # in the band
  - {if: {dist_front: free, incr_threshold: ok, angle: towards}, then: left}
  - {if: {dist_front: free, incr_threshold: ok, angle: parallel}, then: zero}
  - {if: {dist_front: free, incr_threshold: ok, angle: away}, then: right}
  # too far (or the wall turns away: convex corner)
  - {if: {dist_front: free, incr_threshold: far, angle: towards}, then: zero}
  - {if: {dist_front: free, incr_threshold: far, angle: parallel}, then: right}
  - {if: {dist_front: free, incr_threshold: far, angle: away}, then: right_fast}
