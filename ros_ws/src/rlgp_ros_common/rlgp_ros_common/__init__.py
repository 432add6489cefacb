"""ROS 2 helpers every R-LGP node uses: node runner, CallbackPool, parameters, packaged files, message conversions."""
