"""Settings records without code or ROS: the nodes' own settings (``nodes.py``) and the
baselines' (``baselines.py``), below both ``config.py`` (the one reader of preset files) and the
code that uses them (``nodes/``, ``experiments/baselines/``).  The learner's own records stay
beside its equations (``core/clustering.py``, ``core/actor_critic.py``, ``envs.py``)."""
