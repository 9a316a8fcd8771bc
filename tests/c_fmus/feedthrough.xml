<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="FeedThrough" guid="{0b7e91d4-3c55-4f2a-8e1d-feedthrough1}"
  description="One input and one output of every FMI type, fed through at each step (written in C)"
  variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="FeedThrough" canHandleVariableCommunicationStepSize="true"/>
  <UnitDefinitions>
    <Unit name="V"><BaseUnit kg="1" m="2" s="-3" A="-1"/></Unit>
  </UnitDefinitions>
  <TypeDefinitions>
    <SimpleType name="Sign">
      <Enumeration>
        <Item name="negative" value="-1"/><Item name="zero" value="0"/><Item name="positive" value="1"/>
      </Enumeration>
    </SimpleType>
  </TypeDefinitions>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.1"/>
  <ModelVariables>
    <ScalarVariable name="real_in" valueReference="0" causality="input" variability="continuous"
      description="Real input"><Real unit="V" start="0"/></ScalarVariable>
    <ScalarVariable name="real_out" valueReference="1" causality="output" variability="continuous"
      description="gain * real_in"><Real unit="V"/></ScalarVariable>
    <ScalarVariable name="gain" valueReference="2" causality="parameter" variability="fixed"
      description="factor on real_in"><Real start="1"/></ScalarVariable>
    <ScalarVariable name="ratio_in" valueReference="3" causality="input" variability="continuous"
      description="dimensionless Real input"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="ratio_out" valueReference="4" causality="output" variability="continuous"
      description="ratio_in / 2"><Real/></ScalarVariable>
    <ScalarVariable name="int_in" valueReference="0" causality="input" variability="discrete"
      description="Integer input"><Integer start="0"/></ScalarVariable>
    <ScalarVariable name="int_out" valueReference="1" causality="output" variability="discrete"
      description="int_in + offset"><Integer/></ScalarVariable>
    <ScalarVariable name="offset" valueReference="2" causality="parameter" variability="fixed"
      description="added to int_in"><Integer start="0"/></ScalarVariable>
    <ScalarVariable name="sign" valueReference="3" causality="output" variability="discrete"
      description="sign of real_in"><Enumeration declaredType="Sign"/></ScalarVariable>
    <ScalarVariable name="steps" valueReference="4" causality="output" variability="discrete"
      description="steps taken"><Integer/></ScalarVariable>
    <ScalarVariable name="sign_when_zero" valueReference="5" causality="parameter" variability="fixed"
      description="sign put out when real_in is 0"><Enumeration declaredType="Sign" start="0"/></ScalarVariable>
    <ScalarVariable name="bool_in" valueReference="0" causality="input" variability="discrete"
      description="Boolean input"><Boolean start="false"/></ScalarVariable>
    <ScalarVariable name="bool_out" valueReference="1" causality="output" variability="discrete"
      description="bool_in xor invert"><Boolean/></ScalarVariable>
    <ScalarVariable name="invert" valueReference="2" causality="parameter" variability="fixed"
      description="invert bool_in"><Boolean start="false"/></ScalarVariable>
    <ScalarVariable name="string_in" valueReference="0" causality="input" variability="discrete"
      description="String input"><String start=""/></ScalarVariable>
    <ScalarVariable name="string_out" valueReference="1" causality="output" variability="discrete"
      description="prefix + string_in"><String/></ScalarVariable>
    <ScalarVariable name="prefix" valueReference="2" causality="parameter" variability="fixed"
      description="put before string_in"><String start="got "/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="2" dependencies="1"/><Unknown index="5" dependencies="4"/><Unknown index="7" dependencies="6"/>
      <Unknown index="9" dependencies="1"/><Unknown index="10" dependencies=""/><Unknown index="13" dependencies="12"/>
      <Unknown index="16" dependencies="15"/>
    </Outputs>
  </ModelStructure>
</fmiModelDescription>
