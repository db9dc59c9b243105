import sys

from moghs.cli.main import main

sys.exit(main())
