# Fig. 4 of the paper (Sec. VI-B): eight agents carry an octagonal load past 15 ground
# obstacles; six carry at every moment, the other two follow and take over when one must let
# go. Lengths in metres, angles in degrees.
name: fig4
description: >-
  Eight agents carry a regular octagonal load (circumradius 0.25, rods L = 0.3, slack
  dL = 0.06) diagonally across a 3 x 3 field, turning it by 22.5 deg. At every step exactly
  six rods are at L and carry; the other two are free (L, L + dL] and can take over. 15
  ground obstacles: four tall posts (h 0.45) near the walls and 11 low cylinders
  (h 0.06-0.12) that the load passes over and the agents weave around. The paper keeps the
  load horizontal; with one agent moving at a time and six rigid carrying rods that is
  kinematically impossible (a level load has 4 DOF, so the five carriers that hold still fix
  it, and the moving carrier could only circle its node), so the tilt is bounded by 4 deg
  instead (seed 0: level, no arc leaves the start; 2 deg, no path in 120 s CPU; 3 deg,
  solved; 4 deg, seeds 0-4 solved; docs/RESULTS.md).
  Layout drawn once (seed 1) and kept.
field: [[0.0, 3.0], [0.0, 3.0]]
platform:
  regular_polygon: {sides: 8, radius: 0.25}
  rod_length: 0.3
  rod_slack: 0.06
agents:
  radius: 0.05
anchor_agent: 0
obstacles:
  # tall posts
  - {type: cylinder, center: [1.5, 0.3], radius: 0.07, height: 0.45}
  - {type: cylinder, center: [1.5, 2.7], radius: 0.07, height: 0.45}
  - {type: cylinder, center: [0.3, 1.5], radius: 0.07, height: 0.45}
  - {type: cylinder, center: [2.7, 1.5], radius: 0.07, height: 0.45}
  # low cylinders
  - {type: cylinder, center: [2.67, 1.01], radius: 0.053, height: 0.11}
  - {type: cylinder, center: [1.26, 1.63], radius: 0.041, height: 0.105}
  - {type: cylinder, center: [1.6, 1.06], radius: 0.064, height: 0.078}
  - {type: cylinder, center: [1.38, 0.55], radius: 0.052, height: 0.072}
  - {type: cylinder, center: [0.88, 2.15], radius: 0.048, height: 0.089}
  - {type: cylinder, center: [2.08, 1.61], radius: 0.048, height: 0.07}
  - {type: cylinder, center: [0.36, 1.87], radius: 0.066, height: 0.096}
  - {type: cylinder, center: [1.53, 2.16], radius: 0.044, height: 0.109}
  - {type: cylinder, center: [0.41, 2.42], radius: 0.066, height: 0.113}
  - {type: cylinder, center: [2.37, 0.93], radius: 0.046, height: 0.098}
  - {type: cylinder, center: [0.59, 1.45], radius: 0.067, height: 0.085}
start: {position: [0.6, 0.6, 0.2], euler_deg: [0.0, 0.0, 0.0]}
goal: {position: [2.4, 2.4, 0.2], euler_deg: [22.5, 0.0, 0.0]}
# A carrying rod in tension lets go (Sec. VI-B: a lagging agent's rod lengthens and the
# others take over), in the sim and in the agents' beliefs: without it, the agents' carrying
# sets drift from the sim's and the run never reaches the goal (seed 0, in-process).
limits: {max_tilt_deg: 4, cond_bound: 157.0, step: 0.01, max_steps: 5000, goal_tolerance: 0.02,
         release_in_tension: true}
# The anchor agent 0 gets an absolute position fix every step, 1 mm std (Sec. II-A: "at least
# the position of one of the connected robots is assumed to be known"). Without it the swarm's
# estimates drift together by 20-30 mm over a run after a death, farther than the 20 mm goal
# tolerance, and the beliefs' load poses with them (docs/RESULTS.md, faults, "Session 9").
noise: {sigma_theta_deg: 5, sigma_v: 0.001, sigma_fix: 0.001}
