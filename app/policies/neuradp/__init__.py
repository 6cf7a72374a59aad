"""NeurADP: a learned per-worker value of post-decision states inside the assignment ILP.

* :mod:`.features` turns every (worker, candidate action) pair of an epoch into the
  features of that worker's post-decision state (the worker moved one epoch forward
  under the action with the domain's ``apply_action`` + ``advance``) plus fleet context.
* :mod:`.model` is the value network (torch) and its checkpoint format with metadata.
* :mod:`.policy` scores all pairs in one batched forward pass and solves the same
  assignment ILP as Myopic-ILP on ``immediate score + gamma * V``.
* Training (the paper's Algorithm 3) is not part of the service: it lives in the
  simulator client, :mod:`sim_client.training` (``sim_client train``).

Seed convention: ``seed`` picks the order generator (arrival profile + per-epoch location
weights, i.e. the warehouse's demand pattern); day indices pick days. Test days are day
indices 0..499,999; training days are 1,000,000 + k and held-out evaluation days during
training are 500,000 + k, so training never sees a test day.
"""
