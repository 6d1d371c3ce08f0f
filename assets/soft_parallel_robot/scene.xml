<mujoco model="soft_parallel_robot scene">
  <!-- written by scripts/write_asset.py; the robot itself is robot.xml -->
  <include file="robot.xml"/>
  <statistic center="0 0 0.05" extent="0.15"/>
  <visual>
    <headlight ambient="0.25 0.25 0.25" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
    <global azimuth="135" elevation="-20"/>
  </visual>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.35 0.45 0.6" rgb2="0.05 0.05 0.1"
             width="256" height="1536"/>
    <texture name="floor" type="2d" builtin="checker" mark="edge" rgb1="0.22 0.25 0.3"
             rgb2="0.16 0.18 0.22" markrgb="0.6 0.6 0.6" width="256" height="256"/>
    <material name="floor" texture="floor" texuniform="true" texrepeat="20 20" reflectance="0.1"/>
  </asset>
  <worldbody>
    <light name="key" type="directional" pos="0.3 -0.4 0.8" dir="-0.3 0.4 -0.8"/>
    <light name="fill" pos="-0.3 0.3 0.4" dir="0.5 -0.5 -0.5" diffuse="0.3 0.3 0.3"
           castshadow="false"/>
    <geom name="floor" type="plane" size="0.5 0.5 0.01" pos="0 0 -0.01" material="floor"
          contype="0" conaffinity="0"/>
    <camera name="overview" pos="0.3 -0.3 0.15" xyaxes="0.7071 0.7071 0 -0.236 0.236 0.943"/>
  </worldbody>
</mujoco>
