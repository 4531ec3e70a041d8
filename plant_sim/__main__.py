import sys

from plant_sim.process import main

sys.exit(main())
