from exo_gym.cli import main

raise SystemExit(main())
