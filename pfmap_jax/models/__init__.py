"""Stage: the two predictors, side by side.

  ``pfmap``     the paper's model: matched candidates, destination, personality map, shortest path
  ``plus``      ``pfmap_plus``: goal bowl, scaled map, speed profile, the path walked at s(t)
  ``sharding``  ``pfmap``'s jitted chunks over a device mesh, streamed in chunks
"""
