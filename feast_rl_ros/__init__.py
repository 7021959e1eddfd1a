"""feast_rl_ros: the neuromorphic actor-critic of Chevtchenko, Bethi, Ludermir and Afshar
(*A Neuromorphic Architecture for Reinforcement Learning from Real-Valued Observations*) as a
numpy learner (:mod:`feast_rl_ros.core`) and three ROS 2 nodes (:mod:`feast_rl_ros.nodes`)."""

__version__ = "0.1.0"
