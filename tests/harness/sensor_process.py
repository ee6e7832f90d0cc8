"""The stand-in robot's camera and joint-state publishers in a process of their own, so a test can kill
it (SIGKILL: no goodbye on DDS) and start it again, as a crashed driver or a restarted replay would."""

import signal
import threading

from robot import RobotRunner

if __name__ == "__main__":
    runner = RobotRunner(name="sensor_process")
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    done.wait()
    runner.close()
