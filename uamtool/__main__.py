from uamtool.cli import main

main()
