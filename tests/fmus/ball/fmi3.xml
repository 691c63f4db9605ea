<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="ball" instantiationToken="{1b2f3a9c-7d4e-4f11-a0c2-6e5d4c3b2a10}"
  description="bouncing ball with a state event and a time event" generationTool="skidsteer-cosim tests">
  <ModelExchange modelIdentifier="ball" canGetAndSetFMUState="true" providesDirectionalDerivatives="true"/>
  <UnitDefinitions>
    <Unit name="m"><BaseUnit m="1"/></Unit>
    <Unit name="m/s"><BaseUnit m="1" s="-1"/></Unit>
    <Unit name="m/s2"><BaseUnit m="1" s="-2"/></Unit>
    <Unit name="s"><BaseUnit s="1"/></Unit>
  </UnitDefinitions>
  <DefaultExperiment startTime="0" stopTime="3"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous" unit="s"/>
    <Float64 name="h" valueReference="1" causality="output" variability="continuous" initial="exact" unit="m" start="1" description="height"/>
    <Float64 name="der(h)" valueReference="2" causality="local" variability="continuous" initial="calculated" unit="m/s" derivative="1"/>
    <Float64 name="v" valueReference="3" causality="output" variability="continuous" initial="exact" unit="m/s" start="0" reinit="true" description="velocity"/>
    <Float64 name="der(v)" valueReference="4" causality="local" variability="continuous" initial="calculated" unit="m/s2" derivative="3"/>
    <Float64 name="g" valueReference="5" causality="parameter" variability="fixed" unit="m/s2" start="9.81" description="gravity"/>
    <Float64 name="e" valueReference="6" causality="parameter" variability="tunable" start="0.7" min="0" max="1" description="restitution"/>
    <Float64 name="t_push" valueReference="7" causality="parameter" variability="fixed" unit="s" start="1e9" description="time of the push"/>
    <Float64 name="dv_push" valueReference="8" causality="parameter" variability="fixed" unit="m/s" start="0" description="velocity added at t_push"/>
    <Int32 name="bounces" valueReference="9" causality="output" variability="discrete" initial="exact" start="0" description="number of bounces"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="1" dependencies="1"/>
    <Output valueReference="3" dependencies="3"/>
    <Output valueReference="9" dependencies=""/>
    <ContinuousStateDerivative valueReference="2"/>
    <ContinuousStateDerivative valueReference="4"/>
    <EventIndicator valueReference="1"/>
  </ModelStructure>
</fmiModelDescription>
