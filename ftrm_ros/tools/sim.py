"""``ros2 run ftrm_ros sim``: build the :class:`ftrm_ros.ros.node.SimNode`, spin it until it is
done (``sim.duration``), interrupted (SIGINT/SIGTERM: exit 0) or failed (exit 1), then print its
summary; a bad parameter or an unwritable recording path exits 2 before anything runs. With
``replay.input`` set, the run is re-simulated from that file instead (:mod:`ftrm_ros.tools.resim`).
"""
from __future__ import annotations

import argparse
import sys

import rclpy
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

from ftrm_ros.model.errors import ParameterError
from ftrm_ros.ros import realtime
from ftrm_ros.ros.node import SimNode


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``ros2 run ftrm_ros sim``; exits 0 on SIGINT/SIGTERM or at sim.duration."""
    argv = sys.argv if argv is None else argv
    # The physics thread must get the GIL back soon after its sleep ends: with the default 5 ms
    # switch interval a busy executor or recorder thread could hold it for a whole publish period.
    sys.setswitchinterval(2e-4)
    rclpy.init(args=argv)
    parser = argparse.ArgumentParser(prog="sim", description="FTRM simulator node (ROS parameters via --ros-args)")
    parser.add_argument("--executor", choices=("single", "events"), default="single",
                        help="rclpy executor (single: SingleThreadedExecutor, the measured default)")
    args = parser.parse_args(rclpy.utilities.remove_ros_args(argv)[1:])
    node = None
    try:
        try:
            node = SimNode(before_loop=realtime.quiet_collector)  # start-up over: shorter, rarer collector pauses
        except (ParameterError, InvalidParameterValueException, InvalidParameterTypeException) as err:
            print(f"ftrm_sim: bad parameter: {err}", file=sys.stderr)
            return 2
        except OSError as err:
            print(f"ftrm_sim: cannot record to {err.filename or ''}: {err.strerror or err}", file=sys.stderr)
            return 2
        replay = node.engine.config["replay.input"]
        if replay:
            from ftrm_ros.tools.resim import resimulate_and_report
            node.destroy_node()
            node = None
            return resimulate_and_report(replay)
        if args.executor == "events":
            from rclpy.experimental import EventsExecutor
            executor = EventsExecutor()
        else:
            executor = SingleThreadedExecutor()
        node.get_logger().info(f"spinning with the {type(executor).__name__}")
        executor.add_node(node)
        while rclpy.ok() and not node.done:
            executor.spin_once(timeout_sec=0.1)
        if node.loop_error is not None:
            return 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:  # noqa: BLE001
        if rclpy.ok():
            raise
        # SIGINT/SIGTERM shut the context down while the node was being built: a clean stop.
    finally:
        if node is not None:
            node.close()
            print(node.summary())
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
