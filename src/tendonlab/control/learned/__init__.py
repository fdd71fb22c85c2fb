"""Learned controllers: supervised inverse/forward networks and the residual model.

* :mod:`.config`     training configs and the named presets
* :mod:`.mlp`        numpy inference of the networks, normalisation
* :mod:`.model`      :class:`~.model.SupervisedModel` (inverse, forward, Jacobian, refinement),
  :func:`~.model.load_model` for either kind of model file
* :mod:`.refine`     the refinement of the inverse (the one solver, or compiled with numba)
* :mod:`.memory`     the residual memory of the forward model (k-d tree, or a compiled lookup)
* :mod:`.residual`   the calibrated constant-curvature prior plus a learned correction
* :mod:`.training`   training in PyTorch (:func:`~.training.train_supervised`)
* :mod:`.tuning`     hyper-parameter search with Optuna
* :mod:`.checkpoint` the one reader and writer of model and agent files (safetensors + JSON)
* :mod:`.controller` the ``model:PATH`` controller
* :mod:`.runs`       a training run of ``tendonlab train supervised``: rows, fine-tuning, run folder

Importing the package or loading a model for prediction does not import torch.
"""
