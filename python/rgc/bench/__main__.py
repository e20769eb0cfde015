import sys

from rgc.bench import main

sys.exit(main())
