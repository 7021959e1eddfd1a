"""A test robot that knows nothing of feast_rl_ros: a pole on a cart, on wall-clock time or its own.

The physics are CartPole's (gymnasium's equations, Euler steps of ``1 / rate`` s, force
``10 N * clip(linear.x, -1, 1)`` from the latest ``cmd_vel`` Twist, held between commands; a zero
Twist, the neutral command, pushes nothing).  Like a real driver it streams its state whether or
not anyone listens (it imports nothing of this package), and it says an episode is over only
the ways real drivers do:

* ``joint_states`` (sensor_msgs/JointState, best-effort sensor data): joints ``cart`` and
  ``pole_hinge``, position and velocity: the start state when an episode begins, then the
  state after every step;
* ``reward`` (std_msgs/Float32, reliable): +1 each step, 0 on the step the pole falls
  (|angle| > 12 deg or |x| > 2.4);
* ``episode_done`` (std_msgs/Int32, reliable): the length of each finished episode (a fall, or
  the time limit of ``--limit`` steps), sent before the state it ends;
* ``--final-state no``: the robot never publishes the state its episode ended in (the fall):
  it sends the reward and ``episode_done``, then its next start state;
* it resets itself after an end (a new random state), unless told to wait for a reset:
  ``--reset topic`` (std_msgs/Empty on ``reset``) or ``--reset service`` (std_srvs/srv/Empty
  ``reset_robot``; ``--no-answer`` makes the service never answer); ``--bool`` also publishes
  ``fallen`` (std_msgs/Bool) each step; ``--best-effort`` publishes reward and ends best-effort;
* ``--clock SPEED``: a simulator on simulated time.  It publishes ``/clock``
  (rosgraph_msgs/Clock) and runs SPEED times faster than the wall (``--rate`` steps per
  simulated second; ``--clock 5 --rate 20``: 100 steps per wall second); its stamps are
  simulated time.  Nodes with ``use_sim_time: true`` time their rates and timeouts on it.

An episode of length n is n physics steps: with its start state, n + 1 states (n without the
final one).  It counts the commands it got and the neutral ones, and prints ``COMMANDS n
NEUTRAL k``, ``LAST_NEUTRAL 0|1``, the episode lengths and (``--reset topic``) how many ms
after it was sent it acted on each reset (``RESET_LATE_MS``) when it stops (SIGINT/SIGTERM).

    python -m feast_rl_ros.robots.pole_robot [--rate 50] [--limit 500] [--seed 0]
        [--reset self|topic|service] [--final-state yes|no] [--bool] [--best-effort]
        [--clock SPEED]
"""

from __future__ import annotations

import argparse
import math
import signal
import threading
import time

import numpy as np

GRAVITY, CART, POLE, HALF_LENGTH, FORCE = 9.8, 1.0, 0.1, 0.5, 10.0
ANGLE_LIMIT, X_LIMIT = 12 * 2 * math.pi / 360, 2.4


def physics(state: np.ndarray, force: float, dt: float) -> np.ndarray:
    """One Euler step of the cart-pole (gymnasium's CartPole-v1 equations)."""
    x, x_dot, theta, theta_dot = state
    total, pm = CART + POLE, POLE * HALF_LENGTH
    cos, sin = math.cos(theta), math.sin(theta)
    temp = (force + pm * theta_dot ** 2 * sin) / total
    theta_acc = (GRAVITY * sin - cos * temp) / (HALF_LENGTH * (4.0 / 3.0 - POLE * cos ** 2 / total))
    x_acc = temp - pm * theta_acc * cos / total
    return np.array([x + dt * x_dot, x_dot + dt * x_acc, theta + dt * theta_dot,
                     theta_dot + dt * theta_acc])


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate", type=float, default=50.0)
    ap.add_argument("--limit", type=int, default=500)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--reset", choices=("self", "topic", "service"), default="self")
    ap.add_argument("--final-state", choices=("yes", "no"), default="yes",
                    help="publish the state an episode ends in (no: signal the end, then the next"
                    " start state)")
    ap.add_argument("--no-answer", action="store_true", help="the reset service never answers")
    ap.add_argument("--bool", action="store_true")
    ap.add_argument("--best-effort", action="store_true",
                    help="reward and episode ends best-effort (default reliable)")
    ap.add_argument("--clock", type=float, default=0.0, metavar="SPEED",
                    help="publish /clock and run SPEED x faster than the wall (0: wall time)")
    args = ap.parse_args(argv)
    if args.clock < 0 or args.rate <= 0:
        ap.error("--rate must be > 0 and --clock >= 0")
    return args


def main(argv: list[str] | None = None) -> int:
    import rclpy
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import Twist
    from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
    from rclpy.signals import SignalHandlerOptions
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Bool, Empty, Float32, Int32
    from std_srvs.srv import Empty as EmptySrv

    args = parse(argv)
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: stop.set())
    node = rclpy.create_node("pole_robot")
    rng = np.random.default_rng(args.seed)
    signals = qos_profile_sensor_data if args.best_effort else \
        QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    js = node.create_publisher(JointState, "joint_states", qos_profile_sensor_data)
    rew = node.create_publisher(Float32, "reward", signals)
    done = node.create_publisher(Int32, "episode_done", signals)
    fallen_pub = node.create_publisher(Bool, "fallen", signals) if args.bool else None
    final_state = args.final_state == "yes"
    st = {"state": rng.uniform(-0.05, 0.05, 4), "steps": 0, "force": 0.0, "waiting": False,
          "commands": 0, "neutral": 0, "lengths": [], "last_neutral": True, "ticks": 0}
    clock_pub = node.create_publisher(Clock, "/clock", 10) if args.clock else None

    def now() -> object:
        """The time of the robot's stamps: the wall's, or (``--clock``) its simulated time."""
        if clock_pub is None:
            return node.get_clock().now().to_msg()
        ns = round(st["ticks"] * 1e9 / args.rate)
        return Time(sec=ns // 10**9, nanosec=ns % 10**9)

    def on_cmd(msg: Twist) -> None:
        st["commands"] += 1
        zero = not any((msg.linear.x, msg.linear.y, msg.linear.z, msg.angular.x, msg.angular.y,
                        msg.angular.z))
        st["neutral"] += zero
        st["last_neutral"] = zero
        st["force"] = FORCE * max(-1.0, min(1.0, msg.linear.x))

    def send_state() -> None:
        x, x_dot, theta, theta_dot = st["state"].tolist()
        m = JointState(name=["cart", "pole_hinge"], position=[x, theta], velocity=[x_dot, theta_dot])
        m.header.stamp = now()
        js.publish(m)

    def new_episode() -> None:
        st["state"], st["steps"], st["waiting"], st["force"] = rng.uniform(-0.05, 0.05, 4), 0, \
            False, 0.0
        send_state()  # the start state: the first observation of the episode

    def tick() -> None:
        if clock_pub is not None:  # simulated time goes on, a step of 1 / rate per tick
            st["ticks"] += 1
            clock_pub.publish(Clock(clock=now()))
        if st["waiting"]:
            if final_state:
                send_state()  # the state stream goes on while it waits for its reset
            return
        st["state"] = physics(st["state"], st["force"], 1.0 / args.rate)
        st["steps"] += 1
        x, _, theta, _ = st["state"]
        fell = bool(abs(theta) > ANGLE_LIMIT or abs(x) > X_LIMIT)  # a numpy bool serializes as False
        ended = fell or st["steps"] >= args.limit
        rew.publish(Float32(data=0.0 if fell else 1.0))
        if fallen_pub is not None:
            fallen_pub.publish(Bool(data=fell))
        if ended:  # the end goes before the state it ends (or instead of it)
            done.publish(Int32(data=st["steps"]))
            st["lengths"].append(st["steps"])
        if final_state or not ended:
            send_state()
        if ended:
            if args.reset == "self":
                new_episode()
            else:
                st["waiting"] = True

    def on_reset(*req_res: object) -> object:
        new_episode()
        return req_res[-1] if len(req_res) == 2 else None  # a service's response

    def on_reset_topic(msg: Empty, info: object) -> None:
        """A reset topic's message, and how late it is acted on (sent -> now, on this machine's
        wall clock: the test's bridge runs here too)."""
        sent = info.get("source_timestamp") if info else None
        if sent:
            st.setdefault("reset_late", []).append(round((time.time_ns() - sent) / 1e6, 1))
        on_reset(msg)

    node.create_subscription(Twist, "cmd_vel", on_cmd, 10)
    if args.reset == "topic":
        node.create_subscription(Empty, "reset", on_reset_topic, 10)
    elif args.reset == "service":
        if args.no_answer:
            from rclpy.callback_groups import ReentrantCallbackGroup
            from rclpy.task import Future

            async def never(req: object, res: object) -> object:
                st["reset_calls"] = st.get("reset_calls", 0) + 1
                await Future()  # a future nobody completes: the caller never gets an answer
                return res
            # a group of its own: the pending calls must not hold the state stream's timer
            node.create_service(EmptySrv, "reset_robot", never,
                                callback_group=ReentrantCallbackGroup())
        else:
            node.create_service(EmptySrv, "reset_robot", lambda req, res: on_reset(req, res))
    node.create_timer(1.0 / (args.rate * (args.clock or 1.0)), tick)
    new_episode()
    try:
        while not stop.is_set():
            rclpy.spin_once(node, timeout_sec=0.05)
    finally:
        print(f"COMMANDS {st['commands']} NEUTRAL {st['neutral']}", flush=True)
        print(f"RESET_CALLS {st.get('reset_calls', 0)}", flush=True)
        print(f"RESET_LATE_MS {st.get('reset_late', [])}", flush=True)
        print(f"LAST_NEUTRAL {int(st['last_neutral'])}", flush=True)
        print(f"LENGTHS {st['lengths']}", flush=True)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
