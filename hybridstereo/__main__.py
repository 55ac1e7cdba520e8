import sys

from hybridstereo.cli import main

sys.exit(main())
