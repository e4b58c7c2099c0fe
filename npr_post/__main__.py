import sys

from npr_post.cli import main

sys.exit(main())
