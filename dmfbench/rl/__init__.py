"""The learning: the paper's methods on stable-baselines3.

DDPG with the OpenAI HER recipe (``ddpg``, ``compiled_update``), hindsight buffers (``buffers``),
Multi-objective Guided Rewards (``mgr``), Deep Model Fusion (``fusion``), the running
normaliser (``normalize``), weights and training state on disk (``models``, ``snapshot``), the
hyperparameters (``config``), the methods as parsed names (``methods``) and the model a method
and config build (``training``). Nothing here knows about results folders, grids or reports.
"""
