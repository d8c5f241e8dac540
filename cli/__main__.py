from ftcollide.cli.main import run

run()
