import sys

from markerbench.commands.cli import main

sys.exit(main())
