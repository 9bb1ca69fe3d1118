<!-- A 5 cm cube (wood-like, 100 g), body frame at its bottom face centre. -->
<mujoco model="cube">
  <worldbody>
    <body name="object" pos="0 0 0.025">
      <freejoint name="object_joint"/>
      <geom name="cube" type="box" size="0.025 0.025 0.025" mass="0.1" rgba="0.85 0.25 0.2 1"
            friction="1.0 0.005 0.0001"
            solref="0.004 1" condim="4" priority="1"/>
    </body>
  </worldbody>
</mujoco>
