import sys
from se3drake.cli import main
sys.exit(main())
