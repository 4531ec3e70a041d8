"""`python -m hil.pil`: see hil.pil.process."""

from hil.pil.process import main

raise SystemExit(main())
