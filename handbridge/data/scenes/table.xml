<!-- handbridge base scene: floor, a table, lights, cameras, and the two attachment sites.
     Units: m, kg, s. World frame: z up; the table top is the plane z = 0.40.
     hand_mount: where a robot hand's root is attached (its own model frame);
     object_spawn: where an object's body frame is placed (resting on the table top).
     Rendering is set up for software GL: no shadows, no multisampling.
     The table (top and leg) and the objects have stiff contacts (solref 4 ms, two physics steps):
     stiffer than the floating hand's weld (10 ms), so a hand pressed onto them gives way
     before they are penetrated. -->
<mujoco model="handbridge_table">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" cone="elliptic" impratio="10" integrator="implicitfast"/>

  <visual>
    <global offwidth="1920" offheight="1080" azimuth="150" elevation="-25"/>
    <quality shadowsize="0" offsamples="0"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
  </visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.22 0.24 0.27" rgb2="0.30 0.32 0.35"
             width="256" height="256"/>
    <material name="floor" texture="grid" texrepeat="8 8" reflectance="0"/>
    <material name="wood" rgba="0.62 0.46 0.30 1" reflectance="0"/>
  </asset>

  <worldbody>
    <light name="key" pos="0.6 -0.6 1.6" dir="-0.4 0.4 -1" directional="true" castshadow="false"
           diffuse="0.6 0.6 0.6"/>
    <light name="fill" pos="-0.6 0.6 1.4" dir="0.4 -0.4 -1" directional="true" castshadow="false"
           diffuse="0.3 0.3 0.3"/>
    <geom name="floor" type="plane" size="2 2 0.05" material="floor"/>

    <body name="table" pos="0 0 0.38">
      <geom name="table_top" type="box" size="0.30 0.30 0.02" material="wood" friction="0.8"
            solref="0.004 1"/>
      <geom name="table_leg" type="box" pos="0 0 -0.19" size="0.04 0.04 0.17" material="wood"
            solref="0.004 1"/>
    </body>

    <site name="object_spawn" pos="0 0 0.40" size="0.005" group="5"/>
    <site name="hand_mount" pos="0 0 0.60" size="0.005" group="5"/>

    <camera name="front" pos="0.55 0 0.72" xyaxes="0 1 0 -0.3 0 1" fovy="50"/>
    <camera name="side" pos="0 -0.55 0.72" xyaxes="1 0 0 0 0.3 1" fovy="50"/>
    <camera name="top" pos="0 0 1.25" xyaxes="0 -1 0 1 0 0" fovy="45"/>
  </worldbody>
</mujoco>
