import sys

from rllib_mappg.cli import main

sys.exit(main())
