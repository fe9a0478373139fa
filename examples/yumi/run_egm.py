"""Run the Cartesian ES controller on a YuMi arm over ABB EGM (admittance mode).

    python examples/yumi/run_egm.py --policy CHECKPOINT --arm right --robot-port 6512 --loopback
    python examples/yumi/run_egm.py --policy CHECKPOINT --arm right --robot-port 6512 --robot-ip 192.168.125.1

The same command is ``es-impedance yumi ...``; see examples/yumi/README.md for pointing it
at a real robot and for what is and is not guaranteed. ``--help`` lists every option.
"""

import sys

from es_impedance.egm.app import main

if __name__ == "__main__":
    sys.exit(main())
