from sim_bridge.cli import main
import sys

sys.exit(main())
