# A robot wired to the three nodes by parameters alone: the test robot feast_rl_ros/robots/pole_robot.py,
# a pole on a cart that streams sensor_msgs/JointState (joints cart and pole_hinge), a
# std_msgs/Float32 reward (+1 a step, 0 on the step it falls) and a std_msgs/Int32 on
# episode_done when an episode is over, takes geometry_msgs/Twist on cmd_vel and resets itself.
# It publishes no Bool "done" and offers no reset: the episode ends come from its reward and its
# event topic.  The robot's topics are absolute names and the agent runs in a namespace of its own
# (the robot's /reward is not the pipeline's agent/reward).  Walk-through: docs/robots.md.  Run
# (the robot first, then the learner):
#   python -m feast_rl_ros.robots.pole_robot &
#   feast-rl pipeline --preset config/robot_example.yaml --namespace agent --episodes 300 --out runs/robot
/**:
  ros__parameters:
    timing: free_running           # a robot does not wait for the learner
/**/env_bridge:
  ros__parameters:
    source: topics
    rate_hz: 0.0                   # one step per joint_states message (the robot's own rate)
    max_episode_steps: 0           # the robot has its own time limit (episode_done, below)
    # observation x = [cart.position, cart.velocity, pole_hinge.position, pole_hinge.velocity]
    observation_topics: "[{topic: /joint_states, adapter: joint_state, joints: [cart, pole_hinge], fields: [position, velocity], layout: by_joint}]"
    reward_topic: /reward          # Float32 on the ROS graph: no reward_adapter needed
    end_reward: "== 0"             # the fall: terminated (V(t+1) = 0)
    end_topic: /episode_done       # any message on it; after a fall it comes with the 0 reward,
    end_topic_kind: truncated      # alone it is the robot's time limit: truncated
    final_state: published         # the robot publishes the state an episode ends in (the fall);
                                   # not_published: it sends the end, then its next start state
    action_topic: /cmd_vel
    action_adapter: "{adapter: twist_table, fields: [linear.x], table: [[1.0], [-1.0]]}"
    n_actions: [2]                 # push right, push left: the table must have these rows
    neutral_action: ""             # a zero Twist (the default for a Twist table)
    action_timeout: 0.5            # free-running: no action for 0.5 s stops the robot
    reset_topic: ""                # the robot resets itself
/**/clustering:
  ros__parameters:
    state_period: 10.0             # layer state and markers: milliseconds of work, rarely
    n_neurons: [100]
    obs_low: [-2.4, -0.75, -0.2095, -0.75]   # by dimension, in the order above
    obs_high: [2.4, 0.75, 0.2095, 0.75]
    eta: 1.0e-3
    eta_decay_factor: 1.0e-3
    eta_decay_episodes: 100.0
    theta_open: 1.0e-3
    theta_open_decay_factor: 1.0e-3
    theta_open_decay_episodes: 100.0
    eta_td: 0.1
    eta_td_decay_factor: 0.01
    eta_td_decay_episodes: 500.0
    # cart_pole's adopted readings (README, "Readings"), and epsilon over the run's 300 episodes:
    # chosen in process on seeds 400-419 (bench/tools/robot_settings.py, results/robot_settings.json:
    # last 50 >= 2 x first 50 in 20 of 20 seeds, against 8 of 20 as before and 20 of 20 with the
    # cart_pole preset's 500-episode epsilon, whose last 50 are 95 against 220)
    td_timing: before
    td_trace_floor: 0.5
/**/actor_critic:
  ros__parameters:
    gamma: 0.95
    actor_lr: 0.1
    critic_lr: 0.1
    tau_a: 50.0
    tau_c: 10.0
    epsilon_min: 0.01
    epsilon_decay_episodes: 300.0  # the run's length (above); cart_pole: 500 of 1000
