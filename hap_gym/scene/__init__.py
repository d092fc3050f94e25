"""The bookshelf scene, from plain geometry up to the simulator.

layout (shelf boxes and cells, unknown objects: no simulator) < geometry (the same primitives
compiled: distances, validity) < reach (valid IK over any validity model) < taskspace (the
offline grid, online task and object sampling) ; client (an owned PyBullet connection) < bodies
(robot and obstacle bodies) < self_collision (which link pairs to check, cached), bullet_distance
(PyBullet's distance reference), camera < world (the facade that owns the client and keeps the
PyBullet scene and the compiled model in step).
"""
