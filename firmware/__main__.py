import sys

from firmware.process import main

sys.exit(main())
