# The thesis's aluminium-milling program (appendix B7), as RAPID-like motion steps.
#
# Units: positions in m (tool0 = the milling spindle TCP, in base_link), joints in deg.
# Speed words: vmax (the model's limits: joint speeds for MoveJ, 1.0 m/s TCP for
# MoveL/MoveC) or vN (N mm/s TCP, RAPID speeddata); zone words: fine (exact stop) or
# zN (corner blending radius N mm, RAPID zonedata).
#
# Orientation: every target uses B7's `qua = T2quaternion(directkinematic(robot,
# [0 0 0 0 pi/2 0]))`, the flange orientation at the start configuration (the spindle
# TCP has the flange's orientation).
#
# One deliberate deviation from the literal B7 text: B7 writes each circle as
# MoveC(tp1,tp2) MoveC(tp2,tp3) MoveC(tp3,tp4) MoveC(tp4,tp1) after MoveL(tp0). RAPID's
# (and ARTE's) MoveC starts at the current position, so read literally the first arc
# runs from tp0 (0.2 m above the plate) and the second has its via point equal to its
# start (no circle at all). The evident intent — a circle through the four points on
# the plate, entered from above — is what ships: plunge MoveL tp1, MoveC via tp2 to
# tp3, MoveC via tp4 to tp1, then B7's MoveJ tp1 and the retract MoveL tp0. Zones are
# B7's, per arc.
name: aluminium milling, thesis appendix B7
tool: milling_spindle
start_joints_deg: [0, 0, 0, 0, 90, 0]
orientation_from_joints_deg: [0, 0, 0, 0, 90, 0]

routines:
  circleA:
    points: {tp0: [0.7, 0.2033, 0.4], tp1: [0.7, 0.2033, 0.2], tp2: [0.66, 0.2433, 0.2],
             tp3: [0.7, 0.2833, 0.2], tp4: [0.74, 0.2433, 0.2]}
    steps:
      - [MoveL, tp0, vmax, z100]
      - [MoveL, tp1, vmax, fine]
      - [MoveC, tp2, tp3, vmax, fine]
      - [MoveC, tp4, tp1, vmax, fine]
      - [MoveJ, tp1, vmax, fine]
      - [MoveL, tp0, vmax, z100]
  circleB:
    points: {tp0: [1.025, 0.16, 0.4], tp1: [1.025, 0.16, 0.2], tp2: [0.985, 0.2, 0.2],
             tp3: [1.025, 0.24, 0.2], tp4: [1.065, 0.2, 0.2]}
    steps:
      - [MoveL, tp0, vmax, z100]
      - [MoveL, tp1, vmax, fine]
      - [MoveC, tp2, tp3, vmax, z100]
      - [MoveC, tp4, tp1, vmax, fine]
      - [MoveJ, tp1, vmax, fine]
      - [MoveL, tp0, vmax, z100]
  triangle:
    points: {tp1: [0.8, -0.0866, 0.2], tp2: [0.8, 0.0866, 0.2], tp3: [0.95, 0.0, 0.2],
             tp4: [0.8, -0.0866, 0.5]}
    steps:
      - [MoveL, tp4, vmax, z100]
      - [MoveL, tp1, vmax, fine]
      - [MoveL, tp2, vmax, fine]
      - [MoveL, tp3, vmax, fine]
      - [MoveL, tp1, vmax, fine]
      - [MoveL, tp4, vmax, z100]
  circleC:
    points: {tp0: [0.7, -0.2033, 0.4], tp1: [0.7, -0.2033, 0.2], tp2: [0.74, -0.2433, 0.2],
             tp3: [0.7, -0.2833, 0.2], tp4: [0.66, -0.2433, 0.2]}
    steps:
      - [MoveL, tp0, vmax, z100]
      - [MoveL, tp1, vmax, fine]
      - [MoveC, tp2, tp3, vmax, z100]
      - [MoveC, tp4, tp1, vmax, fine]
      - [MoveJ, tp1, vmax, fine]
      - [MoveL, tp0, vmax, z100]
  circleD:
    points: {tp0: [1.025, -0.16, 0.4], tp1: [1.025, -0.16, 0.2], tp2: [1.065, -0.2, 0.2],
             tp3: [1.025, -0.24, 0.2], tp4: [0.985, -0.2, 0.2]}
    steps:
      - [MoveL, tp0, vmax, z100]
      - [MoveL, tp1, vmax, fine]
      - [MoveC, tp2, tp3, vmax, z100]
      - [MoveC, tp4, tp1, vmax, fine]
      - [MoveJ, tp1, vmax, fine]
      - [MoveL, tp0, vmax, z100]
  endpos:
    points: {tpend: [0.7, 0.2033, 0.4]}
    steps:
      - [MoveL, tpend, vmax, z100]

main: [circleA, circleB, triangle, circleC, circleD, endpos]
